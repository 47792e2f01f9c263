//! samosa-mp (work in progress).
