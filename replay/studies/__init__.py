"""Our studies as plugins: a folder per study, its files found through ``hrc_replay.studies``."""
