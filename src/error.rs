//! Library error type. Every variant says what to change.

use std::path::PathBuf;

/// Errors of the slabtrack library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter or study file could not be read or parsed.
    #[error("{file}: {path}: {reason}")]
    Parse {
        /// The file that was read (or `<inline>`).
        file: String,
        /// Field path inside the file, dotted (`track.mortar.model`).
        path: String,
        /// What is wrong and what is expected.
        reason: String,
    },
    /// A parameter value is physically impossible or outside what the model supports.
    #[error("invalid parameter `{path}` = {value}: {reason}")]
    Invalid {
        /// Dotted field path of the offending parameter.
        path: String,
        /// The value as given.
        value: String,
        /// Why it is refused and what would be accepted.
        reason: String,
    },
    /// The requested time step is above the integration scheme's stability limit.
    #[error(
        "`run.dt_s` = {dt_s:e} s is above the stability limit of {scheme} for this model \
         (omega_max = {omega_max:.1} rad/s, with the wheel–rail contacts linearised at \
         {load_margin} times the static wheel load): the largest stable time step is \
         {dt_max_s:e} s; set `run.dt_s` to at most that, or to \"auto\""
    )]
    UnstableTimeStep {
        /// Requested step (s).
        dt_s: f64,
        /// Largest stable step (s).
        dt_max_s: f64,
        /// Highest natural angular frequency of the part the scheme treats explicitly (rad/s).
        omega_max: f64,
        /// The scheme.
        scheme: &'static str,
        /// Wheel load, as a multiple of the static one, at which the contact stiffness is
        /// taken (it grows with the load).
        load_margin: f64,
    },
    /// The run lost numerical stability or produced non-finite values.
    #[error("simulation diverged at t = {time_s:.5} s: {reason}")]
    Diverged {
        /// Time of detection (s).
        time_s: f64,
        /// What was detected.
        reason: String,
    },
    /// An input/output error, with the path involved.
    #[error("{path}: {source}")]
    Io {
        /// File or directory involved.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// Writing or reading a Parquet/Arrow file failed.
    #[error("{path}: {reason}")]
    Store {
        /// File involved.
        path: PathBuf,
        /// Underlying reason.
        reason: String,
    },
    /// A campaign's results directory lacks rows of planned runs (`merge` refuses it).
    #[error("{path}: {missing} planned run(s) have no row yet, so nothing was merged:\n{advice}")]
    Incomplete {
        /// The results directory.
        path: PathBuf,
        /// Number of planned runs without a row.
        missing: usize,
        /// Which shards to run, with the commands.
        advice: String,
    },
    /// A figure could not be prepared or drawn (missing channel or column, unknown image format,
    /// drawing failure).
    #[error("{path}: {reason}")]
    Plot {
        /// Input or output file involved.
        path: PathBuf,
        /// What is wrong and what to change.
        reason: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(
        path: impl Into<String>,
        value: impl ToString,
        reason: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            path: path.into(),
            value: short_number(value.to_string()),
            reason: reason.into(),
        }
    }
}

/// A number written out in hundreds of digits (`1e308` as f64 `Display` prints it) in
/// scientific notation instead; any other text unchanged.
fn short_number(text: String) -> String {
    match text.parse::<f64>() {
        Ok(x) if text.len() > 16 => format!("{x:e}"),
        _ => text,
    }
}

/// Result alias of the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;
