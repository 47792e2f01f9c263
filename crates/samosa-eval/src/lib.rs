//! samosa-eval (work in progress).
