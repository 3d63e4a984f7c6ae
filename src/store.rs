//! Output files at the edge of the engine: Parquet (Arrow) time histories and JSON documents.
//! Every file is written to a temporary name and renamed into place, so a reader never sees a
//! partial file where a complete one is expected.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Array, RecordBatch};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use crate::error::{Error, Result};
use crate::solve::Histories;

/// Writer settings shared by every Parquet file of the engine: zstd level 3, no dictionary
/// encoding (the columns are floats that hardly ever repeat, and a dictionary encoder holds a
/// hash table of each column's values: writing 1 000 histories columns took 84 KB per column
/// and 5–7 times the data with it, 3–3.5 times without, and the files came out 17 % smaller).
pub fn writer_properties() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).expect("valid zstd level"),
        ))
        .set_dictionary_enabled(false)
        .build()
}

fn store_err(path: &Path, e: impl ToString) -> Error {
    Error::Store {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// The temporary sibling a file is written to before being renamed into place.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp-{}", std::process::id()));
    path.with_file_name(name)
}

/// Renames `tmp` to `path` and fsyncs the folder, so that the new name itself survives a power
/// loss (the file's data were synced before).
fn rename_into_place(tmp: &Path, path: &Path) -> Result<()> {
    std::fs::rename(tmp, path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    sync_dir(path.parent().unwrap_or(Path::new(".")))
}

/// Fsyncs a folder (its entries: names created, renamed or removed). A no-op where folders
/// cannot be opened (not Unix).
pub fn sync_dir(dir: &Path) -> Result<()> {
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    if cfg!(unix) {
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(|source| Error::Io {
                path: dir.to_path_buf(),
                source,
            })?;
    }
    Ok(())
}

/// Creates the temporary file `tmp` of `path`; when `path`'s folder does not exist the error
/// names that folder, not the temporary file.
fn create_temp(tmp: &Path, path: &Path) -> Result<File> {
    File::create(tmp).map_err(|source| {
        let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
        match parent {
            Some(dir) if source.kind() == std::io::ErrorKind::NotFound && !dir.is_dir() => {
                Error::Io {
                    path: dir.to_path_buf(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "the folder does not exist; create it first or write elsewhere",
                    ),
                }
            }
            _ => Error::Io {
                path: tmp.to_path_buf(),
                source,
            },
        }
    })
}

/// Whether a file name is one of the engine's temporary names (`NAME.tmp-<pid>` or
/// `NAME.tmp-<host>-<pid>`).
pub fn is_temporary(name: &std::ffi::OsStr) -> bool {
    name.to_string_lossy()
        .rsplit_once(".tmp-")
        .is_some_and(|(_, tail)| {
            tail.rsplit('-')
                .next()
                .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
        })
}

/// Removes the temporary files a killed process left in `dir` (and, with `recursive`, in every
/// folder below it), so that readers of the folder (pyarrow, DuckDB) see only complete files.
/// Call it only while holding the lock of everything below `dir`. Returns how many were removed.
pub fn remove_temporaries(dir: &Path, recursive: bool) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        if kind.is_dir() && recursive {
            removed += remove_temporaries(&entry.path(), true);
        } else if !kind.is_dir()
            && is_temporary(&entry.file_name())
            && std::fs::remove_file(entry.path()).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// Largest run or study file accepted (bytes): 64 MiB, far above any hand-written file (a
/// study listing a million axis values takes some 10 MB), so that a wrong path such as
/// `/dev/zero` is refused instead of read until the memory is gone.
pub const MAX_INPUT_FILE_BYTES: u64 = 64 << 20;

/// Reads a text file of at most `max_bytes` bytes; a larger file (or an endless device such as
/// `/dev/zero`) is refused after reading `max_bytes + 1` bytes.
pub fn read_text_capped(path: &Path, max_bytes: u64) -> Result<String> {
    use std::io::Read;
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut bytes = Vec::new();
    File::open(path)
        .map_err(io)?
        .take(max_bytes + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > max_bytes {
        return Err(store_err(
            path,
            format!("larger than {max_bytes} bytes; give a smaller text file"),
        ));
    }
    String::from_utf8(bytes).map_err(|e| {
        store_err(
            path,
            format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

/// A short, escaped excerpt of a line of some file, safe to put into a message: at most
/// [`EXCERPT_CHARS`] characters, control characters escaped, `…` when cut.
pub fn excerpt(line: &str) -> String {
    let mut out: String = line.chars().take(EXCERPT_CHARS).collect::<String>();
    if line.chars().count() > EXCERPT_CHARS {
        out.push('…');
    }
    format!("`{}`", out.escape_debug())
}

/// Characters of a line quoted by [`excerpt`].
pub const EXCERPT_CHARS: usize = 24;

/// The file-level key-value metadata of a Parquet file for `schema`: every schema metadata
/// entry (engine version, study, parameters, …) and `units`, a JSON object column → unit of
/// the fields with a `unit`. Tools that do not decode the embedded Arrow schema (DuckDB's
/// `parquet_kv_metadata`, polars, pyarrow's `FileMetaData`) see these.
fn key_value_metadata(schema: &Schema) -> Vec<KeyValue> {
    let units: serde_json::Map<String, serde_json::Value> = schema
        .fields()
        .iter()
        .filter_map(|f| Some((f.name().clone(), f.metadata().get("unit")?.clone().into())))
        .collect();
    let mut kv: Vec<KeyValue> = schema
        .metadata()
        .iter()
        .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
        .collect();
    if !units.is_empty() && !schema.metadata().contains_key("units") {
        kv.push(KeyValue::new(
            "units".to_string(),
            serde_json::Value::Object(units).to_string(),
        ));
    }
    kv
}

/// Writes record batches to a Parquet file atomically (temporary file, fsync, rename, fsync of
/// the folder), with the schema metadata and units also as file-level key-value metadata. On
/// any failure (a full disk) the temporary file is removed: nothing half-written stays behind.
pub fn write_parquet_atomic(
    path: &Path,
    schema: Arc<Schema>,
    batches: &[RecordBatch],
) -> Result<()> {
    let tmp = temp_path(path);
    let file = create_temp(&tmp, path)?;
    let written = (|| {
        let mut writer = ArrowWriter::try_new(file, schema.clone(), Some(writer_properties()))
            .map_err(|e| store_err(path, e))?;
        for b in batches {
            writer.write(b).map_err(|e| store_err(path, e))?;
        }
        for kv in key_value_metadata(&schema) {
            writer.append_key_value_metadata(kv);
        }
        let file = writer.into_inner().map_err(|e| store_err(path, e))?;
        file.sync_all().map_err(|source| Error::Io {
            path: tmp.clone(),
            source,
        })
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    rename_into_place(&tmp, path)
}

/// Writes a text file atomically.
pub fn write_text_atomic(path: &Path, text: &str) -> Result<()> {
    use std::io::Write;
    let tmp = temp_path(path);
    let mut file = create_temp(&tmp, path)?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.sync_all())
        .map_err(|source| {
            let _ = std::fs::remove_file(&tmp);
            Error::Io {
                path: tmp.clone(),
                source,
            }
        })?;
    rename_into_place(&tmp, path)
}

/// Writes a JSON document atomically, pretty-printed.
pub fn write_json_atomic(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("JSON serialises");
    write_text_atomic(path, &(text + "\n"))
}

/// The name of this machine (`/proc/sys/kernel/hostname`, else `$HOSTNAME`, else `localhost`):
/// recorded in lock files and temporary names on directories shared by several machines.
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "localhost".to_string())
}

/// Creates `path` with a JSON document unless it exists, atomically even against processes on
/// other machines writing the same path on a shared (NFS) file system: the document is written
/// under a name unique to this host and process, then hard-linked to `path`, which fails if
/// `path` exists (on a file system without hard links it is renamed into place instead).
/// Returns whether this call created the file; when it did not, compare the file that is there.
pub fn write_json_once(path: &Path, value: &serde_json::Value) -> Result<bool> {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp-{}-{}", host_name(), std::process::id()));
    let tmp = path.with_file_name(name);
    let text = serde_json::to_string_pretty(value).expect("JSON serialises");
    std::fs::write(&tmp, text + "\n").map_err(|source| Error::Io {
        path: tmp.clone(),
        source,
    })?;
    let linked = std::fs::hard_link(&tmp, path);
    let created = match linked {
        Ok(()) => true,
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => false,
        Err(_) if !path.exists() => {
            return rename_into_place(&tmp, path).map(|()| true);
        }
        Err(_) => false,
    };
    let _ = std::fs::remove_file(&tmp);
    Ok(created)
}

/// A Float64 field with its unit in the field metadata (`unit`).
pub fn unit_field(name: &str, unit: &str) -> Field {
    Field::new(name, DataType::Float64, false)
        .with_metadata(BTreeMap::from([("unit".to_string(), unit.to_string())]))
}

/// Writes the time histories of one run: columns `time_s`, `front_wheel_m` and one per channel,
/// each with its unit in the field metadata; `metadata` goes into the schema metadata (engine
/// version, resolved parameters, run info).
pub fn write_histories(
    path: &Path,
    h: &Histories,
    metadata: BTreeMap<String, String>,
) -> Result<()> {
    let mut fields = vec![unit_field("time_s", "s"), unit_field("front_wheel_m", "m")];
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(Float64Array::from(h.time_s.clone())),
        Arc::new(Float64Array::from(h.front_wheel_m.clone())),
    ];
    for c in &h.channels {
        fields.push(unit_field(&c.name, c.unit));
        columns.push(Arc::new(Float64Array::from(c.values.clone())));
    }
    let schema = Arc::new(Schema::new(fields).with_metadata(metadata));
    let batch = RecordBatch::try_new(schema.clone(), columns).map_err(|e| store_err(path, e))?;
    write_parquet_atomic(path, schema, &[batch])
}

/// Reads every record batch of a Parquet file.
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>> {
    read_parquet_with_schema(path).map(|(_, batches)| batches)
}

/// Reads a Parquet file: its schema (with the file's key-value metadata) and every batch.
pub fn read_parquet_with_schema(path: &Path) -> Result<(SchemaRef, Vec<RecordBatch>)> {
    let file = File::open(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let builder = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| store_err(path, e))?;
    let schema = builder.schema().clone();
    let batches = builder
        .build()
        .map_err(|e| store_err(path, e))?
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| store_err(path, e))?;
    Ok((schema, batches))
}

/// The values of one points-file column in the widest type of their kind, read exactly: every
/// signed or unsigned integer width as `i128`, every float width as `f64` (widening a float is
/// exact), every string layout (`Utf8`, `LargeUtf8`, `Utf8View`, dictionary-encoded) as
/// `String`.
#[derive(Debug, Clone, PartialEq)]
pub enum PointValues {
    /// Integers of any width.
    Ints(Vec<i128>),
    /// Floats of any width.
    Floats(Vec<f64>),
    /// Strings of any layout.
    Strs(Vec<String>),
}

/// Why a points-file column cannot be taken as values: a value at a row (0-based, counted from
/// the file's first row), or the column's type.
#[derive(Debug, Clone, PartialEq)]
pub enum ColumnFault {
    /// The value at this row, and why.
    Row(usize, String),
    /// The column's type, and why (`"is Boolean, …"`).
    Type(String),
}

/// One column of a points file.
#[derive(Debug, Clone, PartialEq)]
pub struct PointsColumn {
    /// Column name.
    pub name: String,
    /// The Arrow type as written (for messages).
    pub data_type: String,
    /// Every row's value, or why they cannot be read as numbers or strings.
    pub values: std::result::Result<PointValues, ColumnFault>,
}

/// A points file (Parquet, as `sample`, pandas, polars, DuckDB or pyarrow write it) read into
/// plain values: what the planner takes ([`crate::study::Plan::with_points_file`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PointsTable {
    /// Number of rows.
    pub rows: usize,
    /// Every column, in file order.
    pub columns: Vec<PointsColumn>,
    /// The schema's key-value metadata.
    pub metadata: std::collections::HashMap<String, String>,
}

impl PointsTable {
    /// The column of this name (the first, if several share it).
    pub fn column(&self, name: &str) -> Option<&PointsColumn> {
        self.columns.iter().find(|c| c.name == name)
    }
}

/// Reads a points file (any compression the engine is built with: uncompressed, snappy, gzip,
/// lz4, zstd): every column's values, decoded by [`decode_points_column`].
pub fn read_points_table(path: &Path) -> Result<PointsTable> {
    let (schema, batches) = read_parquet_with_schema(path)?;
    let columns = schema
        .fields()
        .iter()
        .map(|field| {
            let parts: Vec<&dyn arrow::array::Array> = batches
                .iter()
                .filter_map(|b| b.column_by_name(field.name()))
                .map(|c| c.as_ref())
                .collect();
            let whole = if parts.is_empty() {
                arrow::array::new_empty_array(field.data_type())
            } else {
                arrow::compute::concat(&parts).map_err(|e| store_err(path, e))?
            };
            Ok(PointsColumn {
                name: field.name().clone(),
                data_type: field.data_type().to_string(),
                values: decode_points_column(&whole),
            })
        })
        .collect::<Result<_>>()?;
    Ok(PointsTable {
        rows: batches.iter().map(RecordBatch::num_rows).sum(),
        columns,
        metadata: schema.metadata().clone().into(),
    })
}

/// A column's values as [`PointValues`]; refuses nulls and types that are neither numbers nor
/// strings.
fn decode_points_column(col: &ArrayRef) -> std::result::Result<PointValues, ColumnFault> {
    use arrow::array::{Array, AsArray};
    use arrow::datatypes::{ArrowPrimitiveType, Float64Type, Int64Type, UInt64Type};

    /// The values of an integer array as `i128` (exact for every integer width).
    fn widen<T: ArrowPrimitiveType>(a: &ArrayRef) -> Vec<i128>
    where
        T::Native: Into<i128>,
    {
        a.as_primitive::<T>()
            .values()
            .iter()
            .map(|&n| n.into())
            .collect()
    }
    /// Whether a column type holds strings: any string layout, or a dictionary of strings.
    fn is_string(t: &DataType) -> bool {
        match t {
            DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View => true,
            DataType::Dictionary(_, v) => is_string(v),
            _ => false,
        }
    }

    if let Some(i) = (0..col.len()).find(|&i| col.is_null(i)) {
        return Err(ColumnFault::Row(
            i,
            "null value; every point needs a value".into(),
        ));
    }
    let dt = col.data_type();
    let cast = |to: &DataType| {
        arrow::compute::cast(col.as_ref(), to)
            .map_err(|e| ColumnFault::Type(format!("is {dt}: {e}")))
    };
    Ok(match dt {
        t if t.is_signed_integer() => {
            PointValues::Ints(widen::<Int64Type>(&cast(&DataType::Int64)?))
        }
        t if t.is_unsigned_integer() => {
            PointValues::Ints(widen::<UInt64Type>(&cast(&DataType::UInt64)?))
        }
        t if t.is_floating() => PointValues::Floats(
            cast(&DataType::Float64)?
                .as_primitive::<Float64Type>()
                .values()
                .to_vec(),
        ),
        // Nulls were refused above.
        t if is_string(t) => PointValues::Strs(
            cast(&DataType::Utf8)?
                .as_string::<i32>()
                .iter()
                .map(|s| s.unwrap_or_default().to_string())
                .collect(),
        ),
        _ => {
            return Err(ColumnFault::Type(format!(
                "is {dt}, neither a number nor a string column"
            )))
        }
    })
}
