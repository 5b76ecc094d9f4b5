//! Matrix products on the `gemm` crate (the only `unsafe` of the fast path) and the
//! element-wise pieces: leaky ReLU, max, the LSTM cell.
#![allow(unsafe_code)]

/// A read-only strided matrix view into a slice, bounds-checked at construction.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MatRef<'a> {
    data: &'a [f32],
    offset: usize,
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> MatRef<'a> {
    /// Element `(r, c)` is `data[offset + r * row_stride + c * col_stride]`. Rows may overlap
    /// (the sliding-window views of the convolutions do).
    ///
    /// Panics when an element lies outside `data`.
    pub fn new(
        data: &'a [f32],
        offset: usize,
        rows: usize,
        cols: usize,
        row_stride: usize,
        col_stride: usize,
    ) -> Self {
        if rows > 0 && cols > 0 {
            let last = offset + (rows - 1) * row_stride + (cols - 1) * col_stride;
            assert!(
                last < data.len(),
                "matrix view reads index {last} of a slice of {}",
                data.len()
            );
        }
        MatRef {
            data,
            offset,
            rows,
            cols,
            row_stride,
            col_stride,
        }
    }

    /// A dense row-major matrix at the start of `data`.
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::new(data, 0, rows, cols, cols, 1)
    }

    /// A column vector.
    pub fn column(data: &'a [f32]) -> Self {
        Self::new(data, 0, data.len(), 1, 1, 1)
    }

    /// The sub-matrix of rows `r..r + rows` and columns `c..c + cols`.
    fn block(self, r: usize, c: usize, rows: usize, cols: usize) -> Self {
        debug_assert!(r + rows <= self.rows && c + cols <= self.cols);
        MatRef {
            offset: self.offset + r * self.row_stride + c * self.col_stride,
            rows,
            cols,
            ..self
        }
    }
}

/// `dst = a * b`, or `dst += a * b` with `accumulate`; `dst` is `a.rows x b.cols` row-major
/// with row stride `dst_row_stride`. Single-threaded.
///
/// NOTE: gemm packs its operands into freshly allocated buffers except for matrix-vector
/// products and products of at most 256 outputs with a row-major `a` and column-major `b`;
/// the streaming step calls only those (see [`matmul_dot`]).
pub(crate) fn matmul(
    dst: &mut [f32],
    dst_row_stride: usize,
    a: MatRef<'_>,
    b: MatRef<'_>,
    accumulate: bool,
) {
    assert_eq!(a.cols, b.rows, "inner dimensions differ");
    let (m, n, k) = (a.rows, b.cols, a.cols);
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        (m - 1) * dst_row_stride + n <= dst.len(),
        "destination too small"
    );
    assert!(n <= dst_row_stride || m == 1, "destination rows overlap");
    // An empty view may sit at the end of its slice; gemm never reads it when k == 0.
    let (a_ptr, b_ptr) = if k == 0 {
        (a.data.as_ptr(), b.data.as_ptr())
    } else {
        (a.data[a.offset..].as_ptr(), b.data[b.offset..].as_ptr())
    };
    // SAFETY: `MatRef::new` checked that every element of `a` and `b` lies inside its slice,
    // and the asserts above that every element of the m x n destination lies inside `dst`
    // without two elements sharing a location; `dst` is borrowed mutably, so it aliases
    // neither operand. With `read_dst` false gemm overwrites `dst` (alpha is ignored), else it
    // computes `1 * dst + 1 * a * b`. `Parallelism::None` keeps it on this thread.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_row_stride as isize,
            accumulate,
            a_ptr,
            a.col_stride as isize,
            a.row_stride as isize,
            b_ptr,
            b.col_stride as isize,
            b.row_stride as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Outputs per block of [`matmul_dot`]: gemm's limit for its unpacked dot-product kernels.
const DOT_BLOCK_OUTPUTS: usize = 256;

/// [`matmul`] for a row-major `a` and column-major `b` (dot products of contiguous rows), cut
/// into blocks that gemm computes with its dot-product kernels: no packing, no allocation.
pub(crate) fn matmul_dot(
    dst: &mut [f32],
    dst_row_stride: usize,
    a: MatRef<'_>,
    b: MatRef<'_>,
    accumulate: bool,
) {
    debug_assert!(a.col_stride == 1 && b.row_stride == 1);
    let (m, n) = (a.rows, b.cols);
    let cols = n.min(DOT_BLOCK_OUTPUTS);
    let rows = (DOT_BLOCK_OUTPUTS / cols).max(1);
    let mut r = 0;
    while r < m {
        let mb = rows.min(m - r);
        let mut c = 0;
        while c < n {
            let nb = cols.min(n - c);
            let d = &mut dst[r * dst_row_stride + c..];
            matmul(
                d,
                dst_row_stride,
                a.block(r, 0, mb, a.cols),
                b.block(0, c, b.rows, nb),
                accumulate,
            );
            c += nb;
        }
        r += mb;
    }
}

/// Leaky ReLU in place, as burn computes it (`x * slope` below zero).
pub(crate) fn leaky_relu(values: &mut [f32], slope: f32) {
    for v in values {
        if *v < 0.0 {
            *v *= slope;
        }
    }
}

/// `dst = max(dst, src)` element-wise.
pub(crate) fn max_assign(dst: &mut [f32], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = d.max(*s);
    }
}

/// Max pool over pitch: `input` is `rows x channels` (`[pitch][channel]`), `out` gets
/// `ceil(rows / kernel)` rows, the last one over the remaining rows (ceil mode).
pub(crate) fn pitch_pool(input: &[f32], channels: usize, kernel: usize, out: &mut [f32]) {
    for (o, block) in out
        .chunks_exact_mut(channels)
        .zip(input.chunks(kernel * channels))
    {
        o.copy_from_slice(&block[..channels]);
        for row in block.chunks_exact(channels).skip(1) {
            max_assign(o, row);
        }
    }
}

/// `e^x` to about 2 ulp (Cephes' `expf`: `2^k * p(r)` with a degree-5 polynomial), written
/// without branches or calls so that loops over it vectorize.
///
/// NOTE: libm's `expf`/`tanhf` are opaque calls, one value at a time; they took 14 % of a
/// streaming step and a quarter of offline generation (the LSTM gates).
#[inline(always)]
fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding 1.5 * 2^23 rounds to the nearest integer in f32 arithmetic and leaves that
    // integer in the low mantissa bits: read it from there (`as i32` would not vectorize).
    const ROUND: f32 = 12_582_912.0;
    const ROUND_BITS: i32 = 0x4B40_0000;
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + ROUND;
    let k = t - ROUND;
    let k_int = t.to_bits() as i32 - ROUND_BITS;
    let r = x - k * LN2_HI - k * LN2_LO;
    let p = 1.987_569_1e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 0.166_666_57;
    let p = p * r + 0.5;
    let p = p * r * r + r + 1.0;
    p * f32::from_bits(((k_int + 127) as u32) << 23)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh` to about 1e-7 absolute: `1 - 2 / (e^(2x) + 1)`.
#[inline(always)]
fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * x) + 1.0)
}

/// One LSTM cell update from the pre-activation gates (`[input, forget, output, cell]`, each
/// `hidden` long): `c = f * c + i * tanh(g)`, `h = o * tanh(c)`, as burn's `Lstm`.
pub(crate) fn lstm_update(gates: &[f32], cell: &mut [f32], hidden: &mut [f32]) {
    let h = cell.len();
    let (i, rest) = gates.split_at(h);
    let (f, rest) = rest.split_at(h);
    let (o, g) = rest.split_at(h);
    let (i, f, o, g, hidden) = (&i[..h], &f[..h], &o[..h], &g[..h], &mut hidden[..h]);
    for j in 0..h {
        cell[j] = sigmoid(f[j]) * cell[j] + sigmoid(i[j]) * tanh(g[j]);
        hidden[j] = sigmoid(o[j]) * tanh(cell[j]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: MatRef<'_>, b: MatRef<'_>) -> Vec<f32> {
        let mut out = vec![0.0; a.rows * b.cols];
        for r in 0..a.rows {
            for c in 0..b.cols {
                out[r * b.cols + c] = (0..a.cols)
                    .map(|k| {
                        a.data[a.offset + r * a.row_stride + k * a.col_stride]
                            * b.data[b.offset + k * b.row_stride + c * b.col_stride]
                    })
                    .sum();
            }
        }
        out
    }

    #[test]
    fn strided_products_match_the_naive_product() {
        let data: Vec<f32> = (0..20_000)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0)
            .collect();
        // Overlapping rows (a sliding window), a transposed operand, blocks of [`matmul_dot`].
        for (m, n, k) in [
            (38, 20, 250),
            (7, 300, 11),
            (50, 1, 600),
            (3, 2, 1),
            (400, 6, 20),
        ] {
            let a = MatRef::new(&data, 5, m, k, 3, 1);
            let b = MatRef::new(&data, 17, k, n, 1, k + 1);
            let expected = naive(a, b);
            let mut out = vec![1.0; m * n];
            matmul_dot(&mut out, n, a, b, false);
            for (x, y) in out.iter().zip(&expected) {
                assert!((x - y).abs() < 1e-3, "{m}x{n}x{k}: {x} vs {y}");
            }
            matmul(&mut out, n, a, b, true);
            for (x, y) in out.iter().zip(&expected) {
                assert!((x - 2.0 * y).abs() < 2e-3);
            }
        }
    }

    #[test]
    fn activations_are_close_to_libm() {
        let mut worst = [0.0f32; 3];
        for k in -200_000..=200_000 {
            let x = k as f32 * 1e-4;
            worst[0] = worst[0].max(((exp(x) - x.exp()) / x.exp()).abs());
            worst[1] = worst[1].max((sigmoid(x) - 1.0 / (1.0 + (-x).exp())).abs());
            worst[2] = worst[2].max((tanh(x) - x.tanh()).abs());
        }
        assert!(
            worst[0] < 5e-7 && worst[1] < 2e-7 && worst[2] < 3e-7,
            "{worst:?}"
        );
        assert!(sigmoid(-1000.0) < 1e-30 && sigmoid(1000.0) == 1.0);
        assert_eq!(tanh(1000.0), 1.0);
        assert_eq!(tanh(-1000.0), -1.0);
    }

    #[test]
    fn pitch_pool_keeps_the_partial_last_window() {
        // 5 rows x 2 channels, kernel 2 -> rows {0,1}, {2,3}, {4}.
        let input = [1.0, -1.0, 3.0, -2.0, 0.0, 5.0, -1.0, 4.0, 2.0, -7.0];
        let mut out = [0.0; 6];
        pitch_pool(&input, 2, 2, &mut out);
        assert_eq!(out, [3.0, -1.0, 0.0, 5.0, 2.0, -7.0]);
    }
}
