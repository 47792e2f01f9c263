//! samosa-datasets (work in progress).
