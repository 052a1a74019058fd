//! Matrix products of row-major `f32` matrices through the `gemm` crate, on the calling
//! thread: the networks split their batch over threads themselves (see `workspace`), so
//! gemm runs without its own parallelism.

/// A row-major matrix, `rows` x `cols`, used as it is or transposed in a product.
#[derive(Clone, Copy, Debug)]
pub struct Matrix<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    transposed: bool,
}

impl<'a> Matrix<'a> {
    /// # Panics
    /// When `data` does not hold `rows * cols` values.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert_eq!(data.len(), rows * cols, "a {rows} x {cols} matrix");
        Self {
            data,
            rows,
            cols,
            transposed: false,
        }
    }

    /// The transpose: the same data read column by column.
    pub fn t(self) -> Self {
        Self {
            transposed: !self.transposed,
            ..self
        }
    }

    /// Rows and columns as the product sees them.
    fn shape(&self) -> (usize, usize) {
        if self.transposed {
            (self.cols, self.rows)
        } else {
            (self.rows, self.cols)
        }
    }

    /// The steps between consecutive rows and consecutive columns, as the product sees them.
    fn strides(&self) -> (isize, isize) {
        let (row, col) = (self.cols as isize, 1);
        if self.transposed {
            (col, row)
        } else {
            (row, col)
        }
    }
}

/// dst = a b, with `dst` row-major `[a rows, b cols]` as the product sees them.
///
/// # Panics
/// When the shapes do not fit together or `dst` has the wrong length.
pub fn matmul(dst: &mut [f32], a: Matrix, b: Matrix) {
    let (m, k) = a.shape();
    let (kb, n) = b.shape();
    assert_eq!(
        k, kb,
        "inner dimensions of a {m} x {k} by {kb} x {n} product"
    );
    assert_eq!(dst.len(), m * n, "the destination of a {m} x {n} product");
    let (a_rs, a_cs) = a.strides();
    let (b_rs, b_cs) = b.strides();
    // SAFETY: gemm reads a at a_rs i + a_cs l for i < m, l < k, which is inside a.data
    // because a.data holds exactly a's rows * cols values in the row-major layout the
    // strides describe; the same for b. It writes dst at n i + j for i < m, j < n, inside
    // dst (m n values, checked above). `dst` is a unique borrow, so it overlaps neither
    // input. With read_dst false, gemm stores a b into dst without reading it.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            a.data.as_ptr(),
            a_cs,
            a_rs,
            b.data.as_ptr(),
            b_cs,
            b_rs,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product by its definition, in f64.
    fn naive(
        a: &[f32],
        (m, k): (usize, usize),
        at: bool,
        b: &[f32],
        n: usize,
        bt: bool,
    ) -> Vec<f64> {
        let get_a = |i: usize, l: usize| if at { a[l * m + i] } else { a[i * k + l] } as f64;
        let get_b = |l: usize, j: usize| if bt { b[j * k + l] } else { b[l * n + j] } as f64;
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k).map(|l| get_a(i, l) * get_b(l, j)).sum();
            }
        }
        out
    }

    #[test]
    fn products_with_either_operand_transposed_match_the_definition() {
        let (m, k, n) = (37, 19, 23);
        let a: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let b: Vec<f32> = (0..k * n)
            .map(|i| ((i * 104_729) % 97) as f32 / 48.0 - 1.0)
            .collect();
        for (at, bt) in [(false, false), (true, false), (false, true), (true, true)] {
            let ma = if at {
                Matrix::new(&a, k, m).t()
            } else {
                Matrix::new(&a, m, k)
            };
            let mb = if bt {
                Matrix::new(&b, n, k).t()
            } else {
                Matrix::new(&b, k, n)
            };
            let mut dst = vec![f32::NAN; m * n];
            matmul(&mut dst, ma, mb);
            let want = naive(&a, (m, k), at, &b, n, bt);
            for (got, want) in dst.iter().zip(want) {
                assert!(
                    (*got as f64 - want).abs() < 1e-5,
                    "{got} vs {want} ({at}, {bt})"
                );
            }
        }
    }
}
