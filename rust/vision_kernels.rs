//! Per-frame kernels of the video measurement (`cilia.vision`): the cilium's sub-pixel outline,
//! the pairing of its two edges into a centreline, and the two-arc fit of that centreline.
//!
//! Each kernel is the NumPy/SciPy computation it replaces in `python/cilia/vision/`, step for
//! step and in the same floating-point precision (`f32` where NumPy computes in `float32`), so
//! that the results agree bit for bit or, where NumPy sums with BLAS in another order, to
//! rounding (`tests/python/test_vision_kernels.py` holds the Python versions as references).
//! Points are interleaved `(u, v)` pairs in flat slices (`[u0, v0, u1, v1, ...]`), in pixels
//! unless said otherwise. The kernels allocate nothing: results and scratch space are the
//! caller's buffers; they never panic on well-sized buffers (the sizes are documented and
//! checked with `assert!`, a caller's bug).
//!
//! * [`gaussian_wrap`], [`gaussian_wrap_f32`]: SciPy's `gaussian_filter1d(mode="wrap")` with
//!   the caller's kernel (the same weights SciPy builds), summed as SciPy's symmetric
//!   `correlate1d` sums.
//! * [`outline_normals`]: the smoothed outline, its outward normals and the sampling maps of
//!   `refine_outline` (`cv2.remap` samples the image between the two steps).
//! * [`edge_crossings`]: where the grey level crosses the edge level along each normal, the
//!   refined outline and the edge contrast.
//! * [`pair_edges`]: each point of one edge paired with its nearest point on the other edge's
//!   polyline (an exact nearest-vertex search, as SciPy's `cKDTree` answers it).
//! * [`otsu_of_values`], [`otsu_of_histogram`]: the two-class threshold of the backlight's
//!   samples (`cilia.vision.region`); [`fit_backlight`], [`backlight_threshold`]: the
//!   quadratic backlight fitted to them and the threshold surface's ratio (to rounding: the
//!   sums and the solve are not BLAS's and LAPACK's).
//! * [`fit_two_arcs`]: the sequential pose fit of both segments and its Gauss–Newton joint
//!   refinement (`cilia.vision.fits`).
//! * [`dark_run_centroid`]: the centroid, summed darkness and half-width of the dark run of
//!   one darkness section across a motion-blurred cilium (`cilia.vision.smear`).

/// `sqrt(x^2 + y^2)` without overflow: the platform's `hypot` with `std` (the C library's, which
/// NumPy's `np.hypot` calls too: the same bits), the `libm` crate's without (it may differ in
/// the last bit).
#[inline]
fn hypot(x: f64, y: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        x.hypot(y)
    }
    #[cfg(not(feature = "std"))]
    {
        libm::hypot(x, y)
    }
}

/// Periodic index `i + offset` into `n` items.
#[inline]
fn wrap(i: usize, offset: isize, n: usize) -> usize {
    (i as isize + offset).rem_euclid(n as isize) as usize
}

/// One channel of a periodic symmetric correlation: `out[i] = w0 x[i] + sum_k w_k (x[i-k] +
/// x[i+k])`, in the order SciPy's `NI_Correlate1D` sums a symmetric kernel (the outermost
/// pair first).
#[inline]
fn correlate_at(x: impl Fn(usize) -> f64, i: usize, n: usize, half: &[f64]) -> f64 {
    let mut sum = x(i) * half[0];
    for k in (1..half.len()).rev() {
        sum += (x(wrap(i, -(k as isize), n)) + x(wrap(i, k as isize, n))) * half[k];
    }
    sum
}

/// SciPy's `gaussian_filter1d(input, sigma, axis=0, mode="wrap")` of `channels` interleaved
/// channels (an `(n, channels)` C-ordered array), float64.
///
/// `weights` is the whole kernel, `2 r + 1` symmetric weights (SciPy's
/// `exp(-x^2 / (2 sigma^2))` over `x = -r..=r`, normalised by its sum; build it once with NumPy
/// for bit-identical weights). The outline is periodic: index `-1` is the last point.
///
/// # Panics
/// If `weights` has an even length, `channels == 0`, `input.len()` is not a multiple of
/// `channels`, or `out.len() != input.len()`.
pub fn gaussian_wrap(input: &[f64], channels: usize, weights: &[f64], out: &mut [f64]) {
    assert!(weights.len() % 2 == 1 && channels > 0 && input.len() % channels == 0);
    assert_eq!(out.len(), input.len());
    let n = input.len() / channels;
    let half = &weights[weights.len() / 2..];
    let r = half.len() - 1;
    for c in 0..channels {
        let x = |j: usize| input[j * channels + c];
        for i in 0..n {
            out[i * channels + c] = if i >= r && i + r < n {
                // Away from the ends: no wrapping.
                let mut sum = x(i) * half[0];
                for k in (1..=r).rev() {
                    sum += (x(i - k) + x(i + k)) * half[k];
                }
                sum
            } else {
                correlate_at(x, i, n, half)
            };
        }
    }
}

/// [`gaussian_wrap`] of one float32 channel: SciPy sums in float64 and stores float32.
///
/// # Panics
/// If `weights` has an even length or `out.len() != input.len()`.
pub fn gaussian_wrap_f32(input: &[f32], weights: &[f64], out: &mut [f32]) {
    assert!(weights.len() % 2 == 1);
    assert_eq!(out.len(), input.len());
    let n = input.len();
    let half = &weights[weights.len() / 2..];
    for (i, slot) in out.iter_mut().enumerate() {
        *slot = correlate_at(|j| f64::from(input[j]), i, n, half) as f32;
    }
}

/// The first half of `refine_outline`: the smoothed outline, its unit outward normals and the
/// points where the image is to be sampled along them.
///
/// * `raw`: the pixel outline, `n` interleaved `(u, v)` points (an OpenCV contour, closed);
/// * `smooth`: the kernel of the outline's smoothing (see [`gaussian_wrap`]), or `None` for
///   none (the outline is `raw`);
/// * `tangent_weights`: the kernel of the more strongly smoothed copy the tangents are taken
///   from (`np.gradient` of it: central differences, one-sided at both ends);
/// * `offsets`: the offsets along the normal where the image is sampled, `k` values \[px\];
/// * out: `outline` and `normal` (`2 n` each), `map_u` and `map_v` (`n k` each, row `i` the
///   samples of point `i`, float32 as `cv2.remap` takes them), `scratch` (`2 n`).
///
/// The normal is the tangent turned clockwise for a counter-clockwise outline (positive
/// shoelace area in `(u, v)`), anticlockwise otherwise: it points out of the dark region.
///
/// # Panics
/// On buffer sizes other than the above.
#[allow(clippy::too_many_arguments)]
pub fn outline_normals(
    raw: &[f64],
    smooth: Option<&[f64]>,
    tangent_weights: &[f64],
    offsets: &[f32],
    outline: &mut [f64],
    normal: &mut [f64],
    map_u: &mut [f32],
    map_v: &mut [f32],
    scratch: &mut [f64],
) {
    let n = raw.len() / 2;
    let k = offsets.len();
    assert!(raw.len() == 2 * n && outline.len() == 2 * n && normal.len() == 2 * n);
    assert!(scratch.len() == 2 * n && map_u.len() == n * k && map_v.len() == n * k);
    match smooth {
        Some(weights) => gaussian_wrap(raw, 2, weights, outline),
        None => outline.copy_from_slice(raw),
    }
    gaussian_wrap(raw, 2, tangent_weights, scratch);
    // np.gradient along the points, then the unit tangent (the norm floored at 1e-12).
    for i in 0..n {
        let (t0, t1) = if n < 2 {
            (0.0, 0.0)
        } else if i == 0 {
            (scratch[2] - scratch[0], scratch[3] - scratch[1])
        } else if i == n - 1 {
            (
                scratch[2 * i] - scratch[2 * i - 2],
                scratch[2 * i + 1] - scratch[2 * i - 1],
            )
        } else {
            (
                (scratch[2 * i + 2] - scratch[2 * i - 2]) / 2.0,
                (scratch[2 * i + 3] - scratch[2 * i - 1]) / 2.0,
            )
        };
        let norm = hypot(t0, t1).max(1e-12);
        normal[2 * i] = t0 / norm;
        normal[2 * i + 1] = t1 / norm;
    }
    // Twice the shoelace area, in NumPy's order (products, differences, then the sum).
    let mut area = 0.0;
    for i in 0..n {
        let j = (i + 1) % n;
        area += raw[2 * i] * raw[2 * j + 1] - raw[2 * j] * raw[2 * i + 1];
    }
    let sign = if 0.5 * area > 0.0 { 1.0 } else { -1.0 };
    for i in 0..n {
        let (tu, tv) = (normal[2 * i], normal[2 * i + 1]);
        normal[2 * i] = tv * sign;
        normal[2 * i + 1] = -tu * sign;
        for (j, offset) in offsets.iter().enumerate() {
            let offset = f64::from(*offset);
            map_u[i * k + j] = (outline[2 * i] + normal[2 * i] * offset) as f32;
            map_v[i * k + j] = (outline[2 * i + 1] + normal[2 * i + 1] * offset) as f32;
        }
    }
}

/// The local edge levels of [`edge_crossings`]: the half level between the dark and bright
/// plateaus and the contrast between them, smoothed along the outline.
pub struct LocalLevel<'a> {
    /// The kernel of the smoothing along the outline (see [`gaussian_wrap`]).
    pub weights: &'a [f64],
    /// Below this smoothed contrast \[grey level\] a point keeps the global level.
    pub min_contrast: f64,
}

/// The second half of `refine_outline`: each outline point moved along its normal to where the
/// grey level crosses the edge level, and the outline's edge contrast.
///
/// * `samples`: the grey levels sampled at `offsets` along each normal, `n` rows of `k`
///   float32 values (`cv2.remap` of the maps of [`outline_normals`]), dark inside first;
/// * `offsets`: the `k` offsets \[px\], evenly spaced;
/// * `outline`, `normal`: from [`outline_normals`], `2 n` each;
/// * `level`: the global threshold \[grey level\]; the edge level is `level + 0.5`, or with
///   `local` the local half level where the local contrast is at least `min_contrast`;
/// * out: `refined` (`2 n`), `scratch` (`4 n` float32).
///
/// The crossing nearest the middle of the samples wins (the lower one of a tie); a point
/// without a crossing stays. Returns the contrast: the upper quartile (NumPy's linear
/// percentile) of the last sample minus the first.
///
/// # Panics
/// On buffer sizes other than the above, `k < 2` or `n == 0`.
#[allow(clippy::too_many_arguments)]
pub fn edge_crossings(
    samples: &[f32],
    offsets: &[f32],
    outline: &[f64],
    normal: &[f64],
    level: f64,
    local: Option<LocalLevel<'_>>,
    refined: &mut [f64],
    scratch: &mut [f32],
) -> f64 {
    let k = offsets.len();
    let n = outline.len() / 2;
    assert!(k >= 2 && n > 0 && samples.len() == n * k);
    assert!(outline.len() == 2 * n && normal.len() == 2 * n && refined.len() == 2 * n);
    assert!(scratch.len() == 4 * n);
    let global = (level + 0.5) as f32;
    let (levels, rest) = scratch.split_at_mut(n);
    let (a, rest) = rest.split_at_mut(n);
    let (b, c) = rest.split_at_mut(n);
    match &local {
        Some(local) => {
            for i in 0..n {
                let row = &samples[i * k..(i + 1) * k];
                let inside = (row[0] + row[1]) / 2.0;
                let outside = (row[k - 2] + row[k - 1]) / 2.0;
                a[i] = 0.5 * (inside + outside);
                b[i] = outside - inside;
            }
            gaussian_wrap_f32(a, local.weights, levels);
            gaussian_wrap_f32(b, local.weights, c);
            let floor = local.min_contrast as f32;
            for i in 0..n {
                // NumPy's `np.where(contrast >= floor, half, global)`: NaN keeps the global.
                if c[i].is_nan() || c[i] < floor {
                    levels[i] = global;
                }
            }
        }
        None => levels.fill(global),
    }
    let centre = (k as f64 - 2.0) / 2.0;
    let step = offsets[1] - offsets[0];
    for i in 0..n {
        let row = &samples[i * k..(i + 1) * k];
        let threshold = levels[i];
        let mut best: Option<(usize, f64)> = None;
        for j in 0..k - 1 {
            if row[j] <= threshold && row[j + 1] > threshold {
                let rank = (j as f64 - centre).abs();
                if best.is_none_or(|(_, r)| rank < r) {
                    best = Some((j, rank));
                }
            }
        }
        let shift = match best {
            Some((j, _)) => {
                let fraction = (threshold - row[j]) / (row[j + 1] - row[j]).max(1e-6);
                offsets[j] + fraction * step
            }
            None => 0.0,
        };
        let shift = f64::from(shift);
        refined[2 * i] = outline[2 * i] + normal[2 * i] * shift;
        refined[2 * i + 1] = outline[2 * i + 1] + normal[2 * i + 1] * shift;
        a[i] = row[k - 1] - row[0];
    }
    percentile_linear(a, 75.0)
}

/// NumPy's `percentile(values, q)` (the default linear method) of `values`, reordering them.
fn percentile_linear(values: &mut [f32], q: f64) -> f64 {
    let n = values.len();
    let index = n as f64 * (q / 100.0) + (1.0 - q / 100.0) - 1.0;
    let low = (libm::floor(index) as usize).min(n - 1);
    let gamma = index - low as f64;
    let cmp = |x: &f32, y: &f32| x.total_cmp(y);
    let (_, lower, upper) = values.select_nth_unstable_by(low, cmp);
    let a = f64::from(*lower);
    let b = upper.iter().copied().min_by(cmp).map_or(a, f64::from);
    let diff = b - a;
    if gamma >= 0.5 {
        b - diff * (1.0 - gamma)
    } else {
        a + diff * gamma
    }
}

/// Pairs every point of `edge` with its nearest point on the polyline `other` (the two edges of
/// the cilium's outline, both from the base).
///
/// * `edge`, `edge_length`: `m` interleaved points and their arclengths along their edge;
/// * `other`, `other_length`: the other edge's `p >= 1` points (a polyline) and arclengths;
/// * `order`: scratch, `p` indices;
/// * out: `mid` (`2 m`, the pairs' midpoints), `s` (`m`, the centreline arclengths
///   `(s_edge + s_other) / 2`) and `width` (`m`, the pairs' distances).
///
/// The nearest vertex of `other` is found exactly (squared distances; the lower index of a
/// tie), then the nearest point on the polyline segment before or after it (the one before on
/// a tie), its arclength interpolated along that segment.
///
/// # Panics
/// On buffer sizes other than the above or an empty `other`.
#[allow(clippy::too_many_arguments)]
pub fn pair_edges(
    edge: &[f64],
    edge_length: &[f64],
    other: &[f64],
    other_length: &[f64],
    order: &mut [usize],
    mid: &mut [f64],
    s: &mut [f64],
    width: &mut [f64],
) {
    let m = edge_length.len();
    let p = other_length.len();
    assert!(p > 0 && edge.len() == 2 * m && other.len() == 2 * p && order.len() == p);
    assert!(mid.len() == 2 * m && s.len() == m && width.len() == m);
    // Vertices sorted along the polyline's longer extent (u or v): a query scans outward from
    // its own coordinate until that gap alone exceeds the best distance found.
    let extent = |axis: usize| {
        let values = other.iter().skip(axis).step_by(2);
        let low = values.clone().copied().fold(f64::INFINITY, f64::min);
        values.copied().fold(f64::NEG_INFINITY, f64::max) - low
    };
    let axis = usize::from(extent(1) > extent(0));
    for (i, slot) in order.iter_mut().enumerate() {
        *slot = i;
    }
    let key = |j: usize| other[2 * j + axis];
    order.sort_unstable_by(|&x, &y| key(x).total_cmp(&key(y)).then(x.cmp(&y)));
    let vertex = |j: usize| (other[2 * j], other[2 * j + 1]);
    let last = p - 1;
    for i in 0..m {
        let (eu, ev) = (edge[2 * i], edge[2 * i + 1]);
        let coordinate = edge[2 * i + axis];
        let start = order.partition_point(|&j| key(j) < coordinate);
        let mut best = (f64::INFINITY, usize::MAX);
        let mut consider = |j: usize| -> bool {
            let gap = coordinate - key(j);
            if gap * gap > best.0 {
                return false;
            }
            let (ou, ov) = vertex(j);
            let (du, dv) = (eu - ou, ev - ov);
            let d2 = du * du + dv * dv;
            if d2 < best.0 || (d2 == best.0 && j < best.1) {
                best = (d2, j);
            }
            true
        };
        for &j in &order[start..] {
            if !consider(j) {
                break;
            }
        }
        for &j in order[..start].iter().rev() {
            if !consider(j) {
                break;
            }
        }
        let nearest = best.1;
        // The segments (nearest - 1, nearest) and (nearest, nearest + 1), clamped at the ends.
        let ends = [
            (nearest.saturating_sub(1), nearest),
            (nearest, (nearest + 1).min(last)),
        ];
        let mut pick = (f64::INFINITY, 0.0, 0usize);
        for (which, &(a, b)) in ends.iter().enumerate() {
            let (au, av) = vertex(a);
            let (bu, bv) = vertex(b);
            let (su, sv) = (bu - au, bv - av);
            let step2 = su * su + sv * sv;
            let (ou, ov) = (eu - au, ev - av);
            let t = ((ou * su + ov * sv) / if step2 > 0.0 { step2 } else { 1.0 }).clamp(0.0, 1.0);
            let (gu, gv) = (ou - t * su, ov - t * sv);
            let d2 = gu * gu + gv * gv;
            if d2 < pick.0 || (which == 0 && d2.is_nan()) {
                pick = (d2, t, which);
            }
        }
        let (d2, t, which) = pick;
        let (a, b) = ends[which];
        let (au, av) = vertex(a);
        let (bu, bv) = vertex(b);
        let (pu, pv) = (au + t * (bu - au), av + t * (bv - av));
        let (la, lb) = (other_length[a], other_length[b]);
        let length = la + t * (lb - la);
        mid[2 * i] = 0.5 * (eu + pu);
        mid[2 * i + 1] = 0.5 * (ev + pv);
        s[i] = 0.5 * (edge_length[i] + length);
        width[i] = libm::sqrt(d2);
    }
}

/// Otsu's threshold of a 256-bin grey-level histogram (`cilia.vision.region._otsu_of_histogram`):
/// the bin that maximises the between-class variance (the first of equal maxima), or `None`
/// when the histogram is empty or holds one level.
pub fn otsu_of_histogram(histogram: &[f64; 256]) -> Option<f64> {
    // NumPy's pairwise sum of whole counts is exact: any order gives the same total.
    let total: f64 = histogram.iter().sum();
    if total.is_nan() || total <= 0.0 {
        return None;
    }
    let mass_total: f64 = histogram
        .iter()
        .enumerate()
        .map(|(level, h)| h * level as f64)
        .sum();
    let (mut weight, mut mass) = (0.0, 0.0);
    let mut best: Option<(usize, f64)> = None;
    let mut any_valid = false;
    for (level, h) in histogram.iter().enumerate() {
        weight += h;
        mass += h * level as f64;
        let (below, above) = (weight, total - weight);
        let between = if below > 0.0 && above > 0.0 {
            any_valid = true;
            let diff = mass / below - (mass_total - mass) / above;
            below * above * (diff * diff)
        } else {
            -1.0
        };
        if best.is_none_or(|(_, b)| between > b) {
            best = Some((level, between));
        }
    }
    if any_valid {
        best.map(|(level, _)| level as f64)
    } else {
        None
    }
}

/// The two-class threshold of sparse grey levels (`cilia.vision.region._otsu_of_values`):
/// Otsu's threshold of their histogram (bins of the values clipped to `[0, 255]` and truncated;
/// 0 when it has none), then four Ridler–Calvard steps toward half-way between the two classes'
/// means. `values` \[grey level\] must be finite.
pub fn otsu_of_values(values: &[f64]) -> f64 {
    let mut histogram = [0.0; 256];
    let mut sums = [0.0; 256];
    for v in values {
        let bin = v.clamp(0.0, 255.0) as usize;
        histogram[bin] += 1.0;
        sums[bin] += v;
    }
    let mut level = otsu_of_histogram(&histogram).unwrap_or(0.0);
    // Cumulative counts and value sums (NumPy's cumsum: in order).
    for bin in 1..256 {
        histogram[bin] += histogram[bin - 1];
        sums[bin] += sums[bin - 1];
    }
    for _ in 0..4 {
        let k = (libm::floor(level).max(0.0) as usize).min(255);
        let (below, above) = (histogram[k], histogram[255] - histogram[k]);
        if below <= 0.0 || above <= 0.0 {
            break;
        }
        level = 0.5 * (sums[k] / below + (sums[255] - sums[k]) / above);
    }
    level
}

/// Terms of the quadratic backlight surface: `1, x, y, x^2, x y, y^2`.
pub const BACKLIGHT_TERMS: usize = 6;

/// The quadratic backlight through the `bright` samples (`cilia.vision.backlight.fit_backlight`):
/// least squares by the normal equations on the bright rows, refitted `iterations - 1` more
/// times on the samples within `[0.8, upper]` times the fit. `values` \[grey level\] holds `m`
/// samples, `design` their `m` rows of [`BACKLIGHT_TERMS`] terms (row-major), `bright` the
/// first selection (updated in place). Writes the coefficients and returns `true`; `false`
/// (and `coefficients` untouched) when fewer than 12 samples are bright or the first normal
/// matrix is singular. A later singular fit or too small a selection keeps the last fit.
///
/// The sums run in sample order, the solve is Gaussian elimination with partial pivoting:
/// NumPy's BLAS and LAPACK round differently, so the coefficients agree with NumPy's to
/// rounding (`tests/python/test_vision_kernels.py`: 1e-12 relative), not bit for bit.
///
/// # Panics
/// If `design.len() != BACKLIGHT_TERMS * values.len()` or `bright.len() != values.len()`.
pub fn fit_backlight(
    values: &[f64],
    design: &[f64],
    bright: &mut [bool],
    iterations: usize,
    upper: f64,
    coefficients: &mut [f64; BACKLIGHT_TERMS],
) -> bool {
    const T: usize = BACKLIGHT_TERMS;
    let m = values.len();
    assert!(design.len() == T * m && bright.len() == m);
    let mut fitted_any = false;
    for _ in 0..iterations {
        if bright.iter().filter(|b| **b).count() < 12 {
            break;
        }
        let mut a = [[0.0; T]; T];
        let mut b = [0.0; T];
        for i in (0..m).filter(|&i| bright[i]) {
            let row = &design[T * i..T * (i + 1)];
            for r in 0..T {
                for c in 0..T {
                    a[r][c] += row[r] * row[c];
                }
                b[r] += row[r] * values[i];
            }
        }
        let Some(solution) = solve_dense(a, b) else {
            break;
        };
        *coefficients = solution;
        fitted_any = true;
        for i in 0..m {
            let row = &design[T * i..T * (i + 1)];
            let fitted: f64 = row
                .iter()
                .zip(coefficients.iter())
                .map(|(d, c)| d * c)
                .sum();
            bright[i] = values[i] > 0.8 * fitted && values[i] < upper * fitted;
        }
    }
    fitted_any
}

/// `a x = b` by Gaussian elimination with partial pivoting; `None` on an exactly zero pivot
/// (LAPACK's `dgesv` reports a singular matrix then).
fn solve_dense<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for col in 0..N {
        let pivot = (col..N)
            .max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))
            .unwrap_or(col);
        if a[pivot][col] == 0.0 || a[pivot][col].is_nan() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..N {
            let l = a[row][col] / a[col][col];
            for k in col..N {
                a[row][k] -= l * a[col][k];
            }
            b[row] -= l * b[col];
        }
    }
    let mut x = [0.0; N];
    for row in (0..N).rev() {
        let mut sum = b[row];
        for k in row + 1..N {
            sum -= a[row][k] * x[k];
        }
        x[row] = sum / a[row][row];
    }
    Some(x)
}

/// The numbers of `cilia.vision.region.threshold_surface`: the backlight fitted on the samples
/// brighter than their two-class threshold ([`otsu_of_values`], two rounds of
/// [`fit_backlight`]), then the dark-to-bright ratio: the two-class threshold of the samples
/// over the surface (times 128, clipped to `[0, 255]`) over 128. `None` when the fit fails or
/// the surface is not positive at every sample. `bright` and `ratio` are scratch (`m` each).
///
/// # Panics
/// On buffer sizes other than those of [`fit_backlight`] and `ratio.len() != values.len()`.
pub fn backlight_threshold(
    values: &[f64],
    design: &[f64],
    bright: &mut [bool],
    ratio: &mut [f64],
) -> Option<([f64; BACKLIGHT_TERMS], f64)> {
    const T: usize = BACKLIGHT_TERMS;
    let m = values.len();
    assert!(ratio.len() == m);
    let level = otsu_of_values(values);
    for (flag, v) in bright.iter_mut().zip(values) {
        *flag = *v > level;
    }
    let mut coefficients = [0.0; T];
    if !fit_backlight(values, design, bright, 2, f64::INFINITY, &mut coefficients) {
        return None;
    }
    for i in 0..m {
        let row = &design[T * i..T * (i + 1)];
        let surface: f64 = row
            .iter()
            .zip(coefficients.iter())
            .map(|(d, c)| d * c)
            .sum();
        if surface.is_nan() || surface <= 0.0 {
            return None;
        }
        ratio[i] = (values[i] / surface * 128.0).clamp(0.0, 255.0);
    }
    Some((coefficients, otsu_of_values(ratio) / 128.0))
}

/// Below this `|t|` the arc kernels use their Taylor series (`cilia.pcc`'s switch).
const SERIES_SWITCH: f64 = 0.1;

/// `sin(t) / t`, exact through 0 (`cilia.pcc.sin_over_t`).
fn sin_over_t(t: f64) -> f64 {
    let t2 = t * t;
    if t.abs() < SERIES_SWITCH {
        1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)))
    } else {
        libm::sin(t) / t
    }
}

/// `(1 - cos t) / t`, exact through 0 (`cilia.pcc.versine_over_t`).
fn versine_over_t(t: f64) -> f64 {
    let t2 = t * t;
    if t.abs() < SERIES_SWITCH {
        t / 2.0 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0))))
    } else {
        let h = libm::sin(t / 2.0);
        2.0 * (h * h) / t
    }
}

/// End point and end angle \[rad\] of segment 1 (curvature `kappa` \[1/m\], length \[m\]) from the
/// base: the origin, tangent +y.
fn first_end(kappa: f64, length: f64) -> ((f64, f64), f64) {
    let t = kappa * length;
    ((length * versine_over_t(t), length * sin_over_t(t)), t)
}

/// `(sum w g, sum g g, n)` pieces of an arc-with-pose fit: `u`, `w` are a point's coordinates
/// along the pose's tangent and toward its +x side, `g = (u^2 + w^2) / 2`.
#[inline]
fn pose_coordinates(x: f64, y: f64, origin: (f64, f64), sin_a: f64, cos_a: f64) -> (f64, f64) {
    let (dx, dy) = (x - origin.0, y - origin.1);
    (dx * sin_a + dy * cos_a, dx * cos_a - dy * sin_a)
}

/// `cilia.vision.fits.fit_arc_with_pose`: the curvature \[1/m\] of the arc through `origin` \[m\]
/// with tangent angle `angle` \[rad\] (from +y toward +x) fitted to `points` (interleaved, model
/// frame \[m\]), and the RMS of its residuals \[m\]; NaN for fewer than 2 points.
pub fn fit_arc_with_pose(points: &[f64], origin: (f64, f64), angle: f64) -> (f64, f64) {
    let n = points.len() / 2;
    let (sin_a, cos_a) = (libm::sin(angle), libm::cos(angle));
    let (mut wg, mut gg) = (0.0, 0.0);
    for i in 0..n {
        let (u, w) = pose_coordinates(points[2 * i], points[2 * i + 1], origin, sin_a, cos_a);
        let g = 0.5 * (u * u + w * w);
        wg += w * g;
        gg += g * g;
    }
    // `gg` is NaN or not positive: no fit (NaN compares false).
    if n < 2 || gg.is_nan() || gg <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let kappa = wg / gg;
    let mut rr = 0.0;
    for i in 0..n {
        let (u, w) = pose_coordinates(points[2 * i], points[2 * i + 1], origin, sin_a, cos_a);
        let r = kappa * (0.5 * (u * u + w * w)) - w;
        rr += r * r;
    }
    (kappa, libm::sqrt(rr / n as f64))
}

/// The curvatures `(q1, q2)` \[1/m\] of both segments and the RMS residuals \[m\] of their fits,
/// as `cilia.vision.fits.fit_segments` computes them with `method="pose"`.
///
/// `first` and `second` are each segment's centreline points (interleaved, model frame \[m\]:
/// base at the origin, base tangent +y); `length1` \[m\] is segment 1's length. Segment 1 is
/// fitted from the base, segment 2 from segment 1's fitted end pose; with `joint` both are then
/// refined together by `iterations` Gauss–Newton steps on the same residuals (`d r2 / d q1` by
/// a central difference of step `1e-4 / length1`), stopping early on a singular step. NaN where
/// a fit is not defined (fewer than 2 points); the joint step only runs on finite curvatures.
pub fn fit_two_arcs(
    first: &[f64],
    second: &[f64],
    length1: f64,
    joint: bool,
    iterations: usize,
) -> ([f64; 2], [f64; 2]) {
    let (q1, rms1) = fit_arc_with_pose(first, (0.0, 0.0), 0.0);
    let (end, angle) = first_end(q1, length1);
    let (q2, rms2) = fit_arc_with_pose(second, end, angle);
    if !(joint && q1.is_finite() && q2.is_finite()) {
        return ([q1, q2], [rms1, rms2]);
    }
    refine_two_arcs(first, second, [q1, q2], length1, iterations)
}

/// The joint refinement of [`fit_two_arcs`] from the curvatures `q` \[1/m\]:
/// `cilia.vision.fits._fit_joint`. `iterations` Gauss–Newton steps on the residuals of both
/// segments' pose fits (segment 2's pose at the end of segment 1, `d r2 / d q1` by a central
/// difference of step `1e-4 / length1`), stopping early on a singular step; returns the
/// curvatures and both segments' RMS residuals \[m\] at them.
pub fn refine_two_arcs(
    first: &[f64],
    second: &[f64],
    mut q: [f64; 2],
    length1: f64,
    iterations: usize,
) -> ([f64; 2], [f64; 2]) {
    let n1 = first.len() / 2;
    let n2 = second.len() / 2;
    // Segment 2's pose (end point, sine and cosine of the end angle) for a q1.
    let pose = |q1: f64| {
        let (end, angle) = first_end(q1, length1);
        (end, libm::sin(angle), libm::cos(angle))
    };
    // Residual `q2 g - w` of segment 2's point i under a pose, and its `g`.
    let residual = |pose: &((f64, f64), f64, f64), i: usize, q2: f64| {
        let (u, w) = pose_coordinates(second[2 * i], second[2 * i + 1], pose.0, pose.1, pose.2);
        (q2 * 0.5 * (u * u + w * w) - w, 0.5 * (u * u + w * w))
    };
    let g1 = |i: usize| 0.5 * (first[2 * i] * first[2 * i] + first[2 * i + 1] * first[2 * i + 1]);
    let h = 1e-4 / length1;
    for _ in 0..iterations {
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n1 {
            let g = g1(i);
            let r = q[0] * g - first[2 * i];
            a11 += g * g;
            b1 += g * r;
        }
        // Segment 2's pose depends on q1 only: three poses per step, not three per point.
        let poses = [q[0], q[0] + h, q[0] - h].map(pose);
        let (mut dd, mut dg, mut gg, mut dr, mut gr) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n2 {
            let (r2, g2) = residual(&poses[0], i, q[1]);
            let plus = residual(&poses[1], i, q[1]).0;
            let minus = residual(&poses[2], i, q[1]).0;
            let d = (plus - minus) / (2.0 * h);
            dd += d * d;
            dg += d * g2;
            gg += g2 * g2;
            dr += d * r2;
            gr += g2 * r2;
        }
        a11 += dd;
        a12 += dg;
        a22 += gg;
        b1 += dr;
        b2 += gr;
        // The 2x2 solve (LAPACK's: partial pivoting); a zero pivot ends the refinement.
        let Some(step) = solve2([[a11, a12], [a12, a22]], [b1, b2]) else {
            break;
        };
        q[0] -= step[0];
        q[1] -= step[1];
    }
    let mut r1 = 0.0;
    for i in 0..n1 {
        let r = q[0] * g1(i) - first[2 * i];
        r1 += r * r;
    }
    let last = pose(q[0]);
    let mut r2 = 0.0;
    for i in 0..n2 {
        let r = residual(&last, i, q[1]).0;
        r2 += r * r;
    }
    (q, [libm::sqrt(r1 / n1 as f64), libm::sqrt(r2 / n2 as f64)])
}

/// `a x = b` for a 2x2 `a` by Gaussian elimination with partial pivoting; `None` for an exactly
/// singular `a` (a zero pivot, as LAPACK's `dgesv` reports it).
fn solve2(a: [[f64; 2]; 2], b: [f64; 2]) -> Option<[f64; 2]> {
    let (a, b) = if a[1][0].abs() > a[0][0].abs() {
        ([a[1], a[0]], [b[1], b[0]])
    } else {
        (a, b)
    };
    if a[0][0] == 0.0 {
        return None;
    }
    let l = a[1][0] / a[0][0];
    let u22 = a[1][1] - l * a[0][1];
    if u22 == 0.0 {
        return None;
    }
    let x2 = (b[1] - l * b[0]) / u22;
    Some([(b[0] - a[0][1] * x2) / a[0][0], x2])
}

/// The dark run of one darkness section (`cilia.vision.smear._run_centroid`): the exposure-
/// averaged position of a motion-blurred cilium across it (DESIGN.md §8).
///
/// `row[j]` is the darkness (0 on the backlight, 1 on the cilium) at `t_j = t0 + j step` \[px\]
/// along the section. A run is a maximal stretch with `row > level` (NaN is not dark); the run
/// that holds `predicted` \[px\] is taken, else the one whose middle is nearest to it (the
/// first of equals). Widened by `margin` samples on each side (the optical blur's tails, not
/// clipped at 0), it gives `[centroid, mass, half]`: `sum(row t) / sum(row)` \[px\], the summed
/// darkness `sum(row) step` \[px\] (the cilium's mean chord across the section) and half the
/// run's extent \[px\]. `[NaN, 0, NaN]` when no sample is dark or the mass is not positive;
/// `[NaN; 3]` when the widened run passes an end of the row or holds a NaN (it leaves the
/// section or the image: no centroid to trust).
pub fn dark_run_centroid(
    row: &[f64],
    t0: f64,
    step: f64,
    predicted: f64,
    level: f64,
    margin: usize,
) -> [f64; 3] {
    let n = row.len();
    let t = |j: usize| t0 + j as f64 * step;
    // The chosen run [start, stop), and the best distance of a run's middle so far.
    let mut chosen: Option<(usize, usize)> = None;
    let mut nearest = f64::INFINITY;
    let mut j = 0;
    while j < n {
        // NaN is never dark: `row[j] > level` is false for it.
        if row[j].partial_cmp(&level) != Some(core::cmp::Ordering::Greater) {
            j += 1;
            continue;
        }
        let start = j;
        while j < n && row[j] > level {
            j += 1;
        }
        let (first, last) = (t(start), t(j - 1));
        if first <= predicted && predicted <= last {
            chosen = Some((start, j));
            break;
        }
        let distance = (0.5 * (first + last) - predicted).abs();
        if distance < nearest {
            nearest = distance;
            chosen = Some((start, j));
        }
    }
    let Some((start, stop)) = chosen else {
        return [f64::NAN, 0.0, f64::NAN];
    };
    if start < margin || stop + margin > n {
        return [f64::NAN; 3];
    }
    let (low, high) = (start - margin, stop + margin);
    let (mut sum, mut moment) = (0.0, 0.0);
    for (k, value) in row[low..high].iter().enumerate() {
        if !value.is_finite() {
            return [f64::NAN; 3];
        }
        sum += value;
        moment += value * t(low + k);
    }
    let mass = sum * step;
    if mass.is_nan() || mass <= 0.0 {
        return [f64::NAN, 0.0, f64::NAN];
    }
    [moment * step / mass, mass, 0.5 * (t(stop - 1) - t(start))]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SciPy's Gaussian kernel of `sigma` (truncate 4).
    fn kernel(sigma: f64) -> std::vec::Vec<f64> {
        let r = (4.0 * sigma + 0.5) as i64;
        let w: std::vec::Vec<f64> = (-r..=r)
            .map(|x| libm::exp(-0.5 / (sigma * sigma) * (x * x) as f64))
            .collect();
        let total: f64 = w.iter().sum();
        w.iter().map(|v| v / total).collect()
    }

    /// A closed, counter-clockwise (positive shoelace area in (u, v)) ellipse of `n` points.
    fn ellipse(n: usize) -> std::vec::Vec<f64> {
        (0..n)
            .flat_map(|i| {
                let a = 2.0 * core::f64::consts::PI * i as f64 / n as f64;
                [50.0 + 30.0 * libm::cos(a), 40.0 + 12.0 * libm::sin(a)]
            })
            .collect()
    }

    #[test]
    fn gaussian_keeps_constants_and_wraps() {
        let w = kernel(1.5);
        let input = [3.0; 10];
        let mut out = [0.0; 10];
        gaussian_wrap(&input, 1, &w, &mut out);
        assert!(out.iter().all(|v| (v - 3.0).abs() < 1e-14));
        // A spike at the first point spreads to the last ones (periodic).
        let mut spike = [0.0; 20];
        spike[0] = 1.0;
        let mut out = [0.0; 20];
        gaussian_wrap(&spike, 1, &w, &mut out);
        assert!((out[1] - out[19]).abs() < 1e-15 && out[19] > 0.1);
        assert!((out.iter().sum::<f64>() - 1.0).abs() < 1e-14);
    }

    #[test]
    fn normals_point_out_of_the_region() {
        let n = 64;
        let raw = ellipse(n);
        let offsets: std::vec::Vec<f32> = (0..13).map(|j| -3.0 + 0.5 * j as f32).collect();
        let (mut outline, mut normal, mut scratch) =
            (vec![0.0; 2 * n], vec![0.0; 2 * n], vec![0.0; 2 * n]);
        let (mut mu, mut mv) = (vec![0.0f32; 13 * n], vec![0.0f32; 13 * n]);
        let w = kernel(3.0);
        outline_normals(
            &raw,
            None,
            &w,
            &offsets,
            &mut outline,
            &mut normal,
            &mut mu,
            &mut mv,
            &mut scratch,
        );
        for i in 0..n {
            let (du, dv) = (raw[2 * i] - 50.0, raw[2 * i + 1] - 40.0);
            assert!(du * normal[2 * i] + dv * normal[2 * i + 1] > 0.0);
            assert!((hypot(normal[2 * i], normal[2 * i + 1]) - 1.0).abs() < 1e-12);
            assert_eq!(mu[i * 13 + 6], outline[2 * i] as f32);
        }
        // The same outline clockwise: the same outward normals.
        let reversed: std::vec::Vec<f64> = raw.chunks(2).rev().flatten().copied().collect();
        let mut normal2 = vec![0.0; 2 * n];
        outline_normals(
            &reversed,
            None,
            &w,
            &offsets,
            &mut outline,
            &mut normal2,
            &mut mu,
            &mut mv,
            &mut scratch,
        );
        for i in 0..n {
            let j = n - 1 - i;
            assert!(normal[2 * i] * normal2[2 * j] + normal[2 * i + 1] * normal2[2 * j + 1] > 0.99);
        }
    }

    #[test]
    fn crossings_find_a_linear_edge() {
        // Samples rising 10 grey levels per offset step from 40: the level 100.5 is crossed at
        // 6.05 steps, i.e. offset -3 + 6.05 * 0.5 = 0.025 px.
        let offsets: std::vec::Vec<f32> = (0..13).map(|j| -3.0 + 0.5 * j as f32).collect();
        let n = 8;
        let samples: std::vec::Vec<f32> = (0..n)
            .flat_map(|_| (0..13).map(|j| 40.0 + 10.0 * j as f32))
            .collect();
        let outline = vec![0.0; 2 * n];
        let normal: std::vec::Vec<f64> = (0..n).flat_map(|_| [1.0, 0.0]).collect();
        let mut refined = vec![0.0; 2 * n];
        let mut scratch = vec![0.0f32; 4 * n];
        let contrast = edge_crossings(
            &samples,
            &offsets,
            &outline,
            &normal,
            100.0,
            None,
            &mut refined,
            &mut scratch,
        );
        assert_eq!(contrast, 120.0);
        assert!((refined[0] - 0.025).abs() < 1e-6 && refined[1] == 0.0);
        // Local levels: the plateaus' half level is (45 + 155) / 2 = 100, crossed at 0.0 px.
        let w = kernel(3.0);
        let local = LocalLevel {
            weights: &w,
            min_contrast: 25.0,
        };
        edge_crossings(
            &samples,
            &offsets,
            &outline,
            &normal,
            0.0,
            Some(local),
            &mut refined,
            &mut scratch,
        );
        assert!(refined[0].abs() < 1e-6);
    }

    #[test]
    fn otsu_splits_two_classes() {
        // 30 values at 40 and 70 at 200: Otsu's first maximum is at 40 (the gap is flat), and
        // Ridler-Calvard moves it to the classes' midpoint, 120.
        let values: std::vec::Vec<f64> = (0..100)
            .map(|i| if i < 30 { 40.0 } else { 200.0 })
            .collect();
        assert_eq!(otsu_of_values(&values), 120.0);
        assert_eq!(otsu_of_values(&[7.0; 10]), 0.0);
        assert_eq!(otsu_of_histogram(&[0.0; 256]), None);
    }

    #[test]
    fn backlight_recovered() {
        // A quadratic backlight sampled on a grid, a dark blob in it: the fit ignores the blob.
        let truth = [150.0, 10.0, -5.0, -20.0, 3.0, -15.0];
        let (mut values, mut design) = (std::vec::Vec::new(), std::vec::Vec::new());
        for i in 0..20 {
            for j in 0..20 {
                let (x, y) = (i as f64 / 9.5 - 1.0, j as f64 / 9.5 - 1.0);
                let row = [1.0, x, y, x * x, x * y, y * y];
                let light: f64 = row.iter().zip(truth).map(|(d, c)| d * c).sum();
                values.push(if (5..9).contains(&i) && (5..12).contains(&j) {
                    40.0
                } else {
                    light
                });
                design.extend_from_slice(&row);
            }
        }
        let mut bright = vec![false; values.len()];
        let mut ratio = vec![0.0; values.len()];
        let (c, cut) = backlight_threshold(&values, &design, &mut bright, &mut ratio).unwrap();
        for (a, b) in c.iter().zip(truth) {
            assert!((a - b).abs() < 1e-9, "{c:?}");
        }
        assert!(cut > 40.0 / 150.0 && cut < 1.0);
        assert_eq!(solve_dense([[0.0; 2]; 2], [1.0; 2]), None);
        let mut none = vec![false; values.len()];
        let mut unused = [0.0; 6];
        assert!(!fit_backlight(
            &values,
            &design,
            &mut none,
            2,
            f64::INFINITY,
            &mut unused
        ));
    }

    #[test]
    fn percentile_is_numpys() {
        let mut v = [4.0f32, 1.0, 3.0, 2.0, 5.0, 9.0];
        // n = 6: index 3.75 between 4 and 5.
        assert_eq!(percentile_linear(&mut v, 75.0), 4.75);
        let mut one = [7.0f32];
        assert_eq!(percentile_linear(&mut one, 75.0), 7.0);
    }

    #[test]
    fn pairing_a_parallel_edge() {
        // Two parallel lines 10 px apart: widths 10, midpoints on the middle line.
        let edge: std::vec::Vec<f64> = (0..20).flat_map(|i| [0.0, i as f64]).collect();
        let length: std::vec::Vec<f64> = (0..20).map(|i| i as f64).collect();
        let other: std::vec::Vec<f64> = (0..40)
            .flat_map(|i| [10.0, 0.5 * i as f64 + 0.25])
            .collect();
        let other_length: std::vec::Vec<f64> = (0..40).map(|i| 0.5 * i as f64).collect();
        let mut order = vec![0; 40];
        let (mut mid, mut s, mut width) = (vec![0.0; 40], vec![0.0; 20], vec![0.0; 20]);
        pair_edges(
            &edge,
            &length,
            &other,
            &other_length,
            &mut order,
            &mut mid,
            &mut s,
            &mut width,
        );
        for i in 1..19 {
            assert!((width[i] - 10.0).abs() < 1e-12);
            assert!((mid[2 * i] - 5.0).abs() < 1e-12 && (mid[2 * i + 1] - i as f64).abs() < 1e-12);
            assert!((s[i] - (i as f64 - 0.125)).abs() < 1e-12);
        }
    }

    #[test]
    fn two_arcs_recovered_exactly() {
        let (l1, k1, k2) = (4e-3, 300.0, -200.0);
        let point = |s: f64| -> (f64, f64) {
            if s <= l1 {
                (s * versine_over_t(k1 * s), s * sin_over_t(k1 * s))
            } else {
                let ((ex, ey), a) = first_end(k1, l1);
                let t = s - l1;
                let (lat, along) = (t * versine_over_t(k2 * t), t * sin_over_t(k2 * t));
                let (sa, ca) = (libm::sin(a), libm::cos(a));
                (ex + lat * ca + along * sa, ey - lat * sa + along * ca)
            }
        };
        let first: std::vec::Vec<f64> = (1..40)
            .flat_map(|i| {
                let p = point(i as f64 * 1e-4);
                [p.0, p.1]
            })
            .collect();
        let second: std::vec::Vec<f64> = (41..78)
            .flat_map(|i| {
                let p = point(i as f64 * 1e-4);
                [p.0, p.1]
            })
            .collect();
        for joint in [false, true] {
            let (q, rms) = fit_two_arcs(&first, &second, l1, joint, 2);
            assert!(
                (q[0] - k1).abs() < 1e-6 * k1 && (q[1] - k2).abs() < 1e-6 * k1.abs(),
                "{q:?}"
            );
            assert!(rms[0] < 1e-9 && rms[1] < 1e-9);
        }
        let (q, _) = fit_two_arcs(&first[..2], &second, l1, true, 2);
        assert!(q[0].is_nan() && q[1].is_nan());
        assert_eq!(solve2([[0.0, 0.0], [0.0, 0.0]], [1.0, 1.0]), None);
    }

    /// A box of darkness 1 over `[a, b]` px on a section of step 0.5 from -20.
    fn boxed(a: f64, b: f64, n: usize) -> std::vec::Vec<f64> {
        (0..n)
            .map(|j| {
                let t = -20.0 + 0.5 * j as f64;
                if (a..=b).contains(&t) {
                    1.0
                } else {
                    0.0
                }
            })
            .collect()
    }

    #[test]
    fn dark_run_centroid_of_a_box_is_its_middle_and_width() {
        let row = boxed(-3.0, 7.0, 81);
        let [c, mass, half] = dark_run_centroid(&row, -20.0, 0.5, 0.0, 0.04, 8);
        assert!((c - 2.0).abs() < 1e-12);
        // 21 samples of 1 at step 0.5.
        assert!((mass - 10.5).abs() < 1e-12);
        assert!((half - 5.0).abs() < 1e-12);
    }

    #[test]
    fn dark_run_centroid_takes_the_run_holding_the_prediction() {
        // A particle at [-15, -12] and the cilium at [1, 5]: the prediction 2 picks the cilium,
        // a prediction in neither picks the nearer run's middle.
        let mut row = boxed(1.0, 5.0, 81);
        for (j, v) in boxed(-15.0, -12.0, 81).iter().enumerate() {
            row[j] += v;
        }
        let [c, ..] = dark_run_centroid(&row, -20.0, 0.5, 2.0, 0.04, 4);
        assert!((c - 3.0).abs() < 1e-12);
        let [c, ..] = dark_run_centroid(&row, -20.0, 0.5, -10.0, 0.04, 4);
        assert!((c + 13.5).abs() < 1e-12);
    }

    #[test]
    fn dark_run_centroid_refuses_a_run_past_the_section_or_over_nan() {
        let row = boxed(-20.0, -10.0, 81);
        assert!(dark_run_centroid(&row, -20.0, 0.5, -15.0, 0.04, 2)[0].is_nan());
        let mut row = boxed(-3.0, 3.0, 81);
        row[40] = f64::NAN; // a NaN inside splits the run; the widened run holds it
        assert!(dark_run_centroid(&row, -20.0, 0.5, 0.0, 0.04, 4)
            .iter()
            .all(|v| v.is_nan()));
        let dark = dark_run_centroid(&[0.0; 30], -7.0, 0.5, 0.0, 0.04, 4);
        assert!(dark[0].is_nan() && dark[1] == 0.0);
    }
}
