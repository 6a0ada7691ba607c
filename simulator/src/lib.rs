//! Simulated devices (placeholder).
