//! sam2 (work in progress).
