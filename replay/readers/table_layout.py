"""The layout of our own Parquet logs, shared by the table reader and writer."""

PARQUET_MAGIC = b"PAR1"
#: Key of our JSON in the Parquet key-value metadata, and what it declares itself to be.
METADATA_KEY = "hrc_replay"
LAYOUT = "hrc-replay/long"
LAYOUT_VERSION = 1
