"""Readers and writers: point clouds, scene folders, Parquet tables, atomic outputs."""
