//! Runner scenarios.
