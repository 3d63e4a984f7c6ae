//! Physical model parts: vehicle, contact, rail and support beams, slabs, mortar, irregularity,
//! and the assembled linear track.

pub mod beam;
pub mod contact;
pub mod irregularity;
pub mod joint;
pub mod mortar;
pub mod slab;
pub mod track;
pub mod vehicle;
pub mod void;
