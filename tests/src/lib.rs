//! Shared helpers for the verification tests.
