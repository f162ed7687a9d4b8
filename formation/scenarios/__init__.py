"""Bundled formation scenarios (TOML); `mavfleet run paper` finds paper.toml here."""
