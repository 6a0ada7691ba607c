//! vinescan daemon library (placeholder).
