"""Run outputs: the parquet table, metrics.json, the Rerun recording, the MCAP log, figures."""
