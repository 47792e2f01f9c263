//! sam2-memory (work in progress).
