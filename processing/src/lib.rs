//! Processing (placeholder).
