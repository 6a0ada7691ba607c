//! System tests (placeholder).
