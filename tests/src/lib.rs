//! Helpers for cross-process end-to-end tests.
