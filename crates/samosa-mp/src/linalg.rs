//! The Kalman filters' matrices (8×8 and 9×9 at most): `nalgebra`'s, with the two
//! constructors the filters write most.

/// A dense f64 matrix.
pub type Mat = nalgebra::DMatrix<f64>;

/// The square matrix with `values` on its diagonal.
pub fn diag(values: &[f64]) -> Mat {
    Mat::from_diagonal(&nalgebra::DVector::from_column_slice(values))
}

/// `values` as one column.
pub fn column(values: &[f64]) -> Mat {
    Mat::from_column_slice(values.len(), 1, values)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_times_matrix_is_identity() {
        let m = Mat::from_row_slice(3, 3, &[0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 4.0]);
        let p = &m * &m.clone().try_inverse().unwrap();
        assert!((p - Mat::identity(3, 3)).abs().max() < 1e-12);
        assert!(Mat::zeros(2, 2).try_inverse().is_none());
        assert_eq!(diag(&[1.0, 2.0])[(1, 1)], 2.0);
        assert_eq!(column(&[1.0, 2.0, 3.0]).shape(), (3, 1));
    }
}
