"""The per-sequence HDF5 file: the one contract between conversion and loading."""

from .schema import FORMAT_VERSION, SCHEMA, DatasetSpec, SequenceFile, open_sequence, sequence_image

__all__ = ["FORMAT_VERSION", "SCHEMA", "DatasetSpec", "SequenceFile", "open_sequence", "sequence_image"]
