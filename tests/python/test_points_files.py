"""Points files as the Python ecosystem writes them: every compression codec, integer and
float width and string layout that converts without loss is read; lossy values are refused
with a message naming the file, the column, the row and what to change.

The inputs are written by pyarrow, pandas, polars and DuckDB themselves (never by slabtrack).
The independent check: every accepted file plans exactly the same runs (run ids hash the
resolved parameters bit for bit) as the plain float64 / int64 / string reference file, and the
stored axis values are the numbers written.
"""

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from conftest import slabtrack

SPEEDS = [250.0, 350.0]  # whole and exact in float16, so every width holds them exactly
SEEDS = [3, 7]
SOURCE = ["none", "none"]


def reference_table():
    return pa.table(
        {
            "run.speed_kmh": pa.array(SPEEDS, pa.float64()),
            "irregularity.seed": pa.array(SEEDS, pa.uint64()),
            "irregularity.source": pa.array(SOURCE, pa.string()),
        }
    )


def run_points(study, points, out):
    return slabtrack("run", study, "--points", points, "--out", out, "-j", "1", check=False)


def planned(study, points, out):
    """(run ids, speeds, seeds) stored by `run --points` for a points file."""
    p = run_points(study, points, out)
    assert p.returncode == 0, p.stderr
    t = pq.read_table(out / "metrics.parquet")
    assert t.column("status").to_pylist() == ["ok", "ok"]
    return (
        t.column("run_id").to_pylist(),
        t.column("run.speed_kmh").to_pylist(),
        t.column("irregularity.seed").to_pylist(),
    )


@pytest.fixture
def reference(tiny_study, tmp_path):
    path = tmp_path / "reference.parquet"
    pq.write_table(reference_table(), path, compression="none")
    ids, speeds, seeds = planned(tiny_study, path, tmp_path / "ref_out")
    assert speeds == SPEEDS and seeds == SEEDS
    return ids


def same_runs(study, path, tmp_path, reference):
    ids, speeds, seeds = planned(study, path, tmp_path / (path.stem + "_out"))
    assert ids == reference, f"{path.name}: other run ids than the reference"
    assert speeds == SPEEDS and seeds == SEEDS


@pytest.mark.parametrize("codec", ["none", "snappy", "gzip", "zstd", "lz4"])
def test_pyarrow_every_codec(codec, tiny_study, tmp_path, reference):
    path = tmp_path / f"pa_{codec}.parquet"
    pq.write_table(reference_table(), path, compression=codec)
    stored = {"none": "UNCOMPRESSED"}.get(codec, codec.upper())  # pyarrow reports LZ4_RAW as LZ4
    assert pq.read_metadata(path).row_group(0).column(0).compression == stored
    same_runs(tiny_study, path, tmp_path, reference)


WIDTHS = {
    # speed column (a real-valued field), seed column (a whole-number field)
    "float16_uint8": (pa.float16(), pa.uint8()),
    "float32_uint16": (pa.float32(), pa.uint16()),
    "int16_int32": (pa.int16(), pa.int32()),
    "int64_int64": (pa.int64(), pa.int64()),
    "uint32_uint32": (pa.uint32(), pa.uint32()),
    "uint16_whole_float64": (pa.uint16(), pa.float64()),
}


@pytest.mark.parametrize("name", list(WIDTHS))
def test_pyarrow_number_widths(name, tiny_study, tmp_path, reference):
    speed_type, seed_type = WIDTHS[name]
    speed = pa.array(SPEEDS, pa.float64()).cast(speed_type)
    seed = pa.array(SEEDS, pa.uint64()).cast(seed_type)
    table = pa.table(
        {"run.speed_kmh": speed, "irregularity.seed": seed, "irregularity.source": SOURCE}
    )
    path = tmp_path / f"pa_{name}.parquet"
    pq.write_table(table, path)
    assert pq.read_schema(path).field("run.speed_kmh").type == speed_type
    same_runs(tiny_study, path, tmp_path, reference)


@pytest.mark.parametrize(
    "string_type",
    [pa.large_string(), pa.string_view(), pa.dictionary(pa.int32(), pa.string())],
    ids=["large_string", "string_view", "dictionary"],
)
def test_pyarrow_string_layouts(string_type, tiny_study, tmp_path, reference):
    table = reference_table().set_column(
        2, "irregularity.source", pa.array(SOURCE, pa.string()).cast(string_type)
    )
    path = tmp_path / "strings.parquet"
    pq.write_table(table, path)
    assert pq.read_schema(path).field("irregularity.source").type == string_type
    same_runs(tiny_study, path, tmp_path, reference)


def test_pandas_default_writer(tiny_study, tmp_path, reference):
    pd = pytest.importorskip("pandas")
    df = pd.DataFrame(
        {"run.speed_kmh": SPEEDS, "irregularity.seed": SEEDS, "irregularity.source": SOURCE}
    )
    assert str(df["irregularity.seed"].dtype) == "int64"
    path = tmp_path / "pandas.parquet"
    df.to_parquet(path)  # snappy, int64, pandas 3: large_string
    same_runs(tiny_study, path, tmp_path, reference)


def test_polars_default_writer(tiny_study, tmp_path, reference):
    pl = pytest.importorskip("polars")
    df = pl.DataFrame(
        {
            "run.speed_kmh": pl.Series(SPEEDS, dtype=pl.Float32),
            "irregularity.seed": pl.Series(SEEDS, dtype=pl.Int64),
            "irregularity.source": SOURCE,
        }
    )
    for codec in ["zstd", "lz4", "snappy", "uncompressed"]:
        path = tmp_path / f"polars_{codec}.parquet"
        df.write_parquet(path, compression=codec)
        same_runs(tiny_study, path, tmp_path, reference)


def test_duckdb_default_writer(tiny_study, tmp_path, reference):
    duckdb = pytest.importorskip("duckdb")
    for codec in ["snappy", "gzip", "zstd", "uncompressed"]:
        path = tmp_path / f"duckdb_{codec}.parquet"
        duckdb.sql(
            f"""COPY (SELECT * FROM (VALUES (250.0::DOUBLE, 3::INTEGER, 'none'),
                                           (350.0::DOUBLE, 7::INTEGER, 'none'))
                      AS t("run.speed_kmh", "irregularity.seed", "irregularity.source"))
                TO '{path}' (FORMAT parquet, COMPRESSION {codec})"""
        )
        same_runs(tiny_study, path, tmp_path, reference)


LOSSY = {
    # column, values, row named, words of the reason
    "int_beyond_2^53": ("run.speed_kmh", pa.array([250, 2**53 + 1], pa.int64()), 1, "no exact float64"),
    "negative_seed": ("irregularity.seed", pa.array([3, -1], pa.int64()), 1, "whole numbers from 0"),
    "fractional_seed": ("irregularity.seed", pa.array([2.5, 7.0], pa.float64()), 0, "not a whole number"),
    "null_speed": ("run.speed_kmh", pa.array([250.0, None], pa.float64()), 1, "null value"),
    "nan_speed": ("run.speed_kmh", pa.array([float("nan"), 250.0], pa.float64()), 0, "not a finite number"),
    "string_speed": ("run.speed_kmh", pa.array(["fast", "slow"], pa.large_string()), None, "a string column"),
    "number_source": ("irregularity.source", pa.array([1, 2], pa.int8()), None, "a number column"),
}


@pytest.mark.parametrize("case", list(LOSSY))
def test_lossy_values_are_refused_naming_file_column_row(case, tiny_study, tmp_path):
    column, values, row, words = LOSSY[case]
    table = reference_table()
    table = table.set_column(table.schema.get_field_index(column), column, values)
    path = tmp_path / f"{case}.parquet"
    pq.write_table(table, path, compression="snappy")
    p = run_points(tiny_study, path, tmp_path / "out")
    assert p.returncode != 0
    where = f"column '{column}'" + (f" row {row}" if row is not None else "")
    assert str(path) in p.stderr and where in p.stderr and words in p.stderr, p.stderr
    assert "panicked" not in p.stderr
