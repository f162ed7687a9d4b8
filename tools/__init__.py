"""The mavfleet command line, the in-process vehicle API, benchmarks and instruments."""
