"""nutmon.service.ingest: your own telemetry in. A mapping file says where each quantity is in a table
(CSV, Parquet, .npz) and in what unit and axes; the table becomes samples on nutmon's time grid and a
recording like the recorder's (`nutmon import`), or goes to the monitor directly (`monitor --input`).

Layer: may import recording, sim (files, model) and schemas. README.md beside it documents every key of
the mapping file.
"""

from nutmon.service.ingest.mapping import Mapping, load_mapping, mapping_from_document
from nutmon.service.ingest.samples import ImportSummary, Samples, normalise
from nutmon.service.ingest.tables import Columns, read_columns
from nutmon.service.ingest.write import import_traffic, write_recording

__all__ = [
    "Columns",
    "ImportSummary",
    "Mapping",
    "Samples",
    "import_traffic",
    "load_mapping",
    "mapping_from_document",
    "normalise",
    "read_columns",
    "write_recording",
]
