"""Rewrites every part of a cassette dataset in place with another tool, keeping the documented
column types and cassette's key-value metadata, the way a user editing a dataset would.

usage: rewrite_parts.py TOOL DATASET    (TOOL: one of the names in WRITERS)
"""
import glob, os, sys

import pyarrow as pa
import pyarrow.parquet as pq


def kv(path):
    meta = pq.read_metadata(path).metadata or {}
    return {k.decode(): v.decode() for k, v in meta.items() if k.startswith(b"cassette.")}


def pyarrow_roundtrip(src, dst):
    # The first case found: read and write back unchanged (list children become "element").
    pq.write_table(pq.read_table(src), dst)


def pyarrow_variants(src, dst):
    # Nullable fields, variable-length lists instead of fixed-size ones, dictionary encoding,
    # gzip, data page v2 and row groups of 7 rows (episodes span row groups).
    t = pq.read_table(src)
    def loose(f):
        ty = pa.list_(f.type.value_type) if pa.types.is_fixed_size_list(f.type) else f.type
        return pa.field(f.name, ty, nullable=True)
    schema = pa.schema([loose(f) for f in t.schema], metadata=t.schema.metadata)
    pq.write_table(t.cast(schema), dst, compression="gzip", use_dictionary=True, row_group_size=7,
                   data_page_version="2.0")


def pyarrow_codecs(src, dst):
    # Brotli for the vectors, LZ4 (raw) for the rest, plain encoding.
    t = pq.read_table(src)
    codecs = {f.name: "brotli" if pa.types.is_fixed_size_list(f.type) else "lz4" for f in t.schema}
    pq.write_table(t, dst, compression=codecs, use_dictionary=False)


def polars_writer(compression, row_group_size):
    def write(src, dst):
        import polars as pl
        pl.read_parquet(src).write_parquet(dst, compression=compression, row_group_size=row_group_size,
                                           metadata=kv(src))
    return write


def duckdb_writer(src, dst):
    import duckdb
    pairs = ", ".join("'{}': '{}'".format(k, v.replace("'", "''")) for k, v in kv(src).items())
    duckdb.sql(f"COPY (SELECT * FROM read_parquet('{src}')) TO '{dst}' "
               f"(FORMAT parquet, COMPRESSION snappy, ROW_GROUP_SIZE 2048, KV_METADATA {{{pairs}}})")


WRITERS = {
    "pyarrow": pyarrow_roundtrip,
    "pyarrow-variants": pyarrow_variants,
    "pyarrow-codecs": pyarrow_codecs,
    "polars-zstd": polars_writer("zstd", 5),
    "polars-uncompressed": polars_writer("uncompressed", None),
    "duckdb": duckdb_writer,
}

tool, dataset = sys.argv[1], sys.argv[2]
for part in sorted(glob.glob(os.path.join(dataset, "data", "part-*.parquet"))):
    tmp = part + ".rewrite"
    WRITERS[tool](part, tmp)
    os.replace(tmp, part)
