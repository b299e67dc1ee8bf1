"""File formats and paths: the only part of fragtrack that opens files."""
