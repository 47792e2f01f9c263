//! hiera (work in progress).
