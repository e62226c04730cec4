//! Program files: every construct, every checker error, round trips.
