//! sam2-decoder (work in progress).
