//! The synthesis of an internal geomagnetic field model (IGRF) from its Schmidt
//! semi-normalised Gauss coefficients, point by point: the field's spherical components, or
//! the potential. The model, its files and its time interpolation are Python's
//! (`python/attrecon/environment/magfield.py`, docs/models/magnetic-field.md has the maths);
//! this is the loop over degrees and orders, with every operation in the order the numpy
//! version of the same recursions takes, so that both give the same numbers to the bit.
//!
//! Coefficients are packed by degree then order, `(n, m)` at `n (n + 1) / 2 + m` for
//! `0 <= m <= n <= nmax` (the `n = 0` entry unused), each linear in time:
//! `g = g_start + g_slope dt` with `dt` in years from the interval's start.

// Unit symbols keep their case in names, as docs/conventions.md asks.
#![allow(non_snake_case)]

use std::fmt;

/// The highest degree accepted (IGRF stops at 13; the recursions are stable far beyond).
pub const MAX_DEGREE: usize = 100;

/// Why a synthesis refused its input.
#[derive(Clone, Debug, PartialEq)]
pub enum SynthesisError {
    Degree(usize),
    Length {
        name: &'static str,
        len: usize,
        expected: String,
    },
}

impl fmt::Display for SynthesisError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SynthesisError::Degree(n) => {
                write!(f, "the degree {n} is outside 1 ..= {MAX_DEGREE}")
            }
            SynthesisError::Length {
                name,
                len,
                expected,
            } => write!(f, "{name} has {len} entries; expected {expected}"),
        }
    }
}

impl std::error::Error for SynthesisError {}

/// The model's coefficients over one interval of its time axis, packed (see the module).
#[derive(Clone, Copy, Debug)]
pub struct Coefficients<'a> {
    pub nmax: usize,
    pub reference_radius_km: f64,
    pub g_start_nT: &'a [f64],
    pub g_slope_nT_yr: &'a [f64],
    pub h_start_nT: &'a [f64],
    pub h_slope_nT_yr: &'a [f64],
}

/// The points in the geocentric spherical frame of ITRS: radius (km), cos and sin of the
/// colatitude and of the east longitude, and the time (years) since the coefficients'
/// interval began (one for every point, or a single one for all).
#[derive(Clone, Copy, Debug)]
pub struct Points<'a> {
    pub radius_km: &'a [f64],
    pub cos_colatitude: &'a [f64],
    pub sin_colatitude: &'a [f64],
    pub cos_longitude: &'a [f64],
    pub sin_longitude: &'a [f64],
    pub dt_yr: &'a [f64],
}

/// The field's components along the radius, the colatitude and the longitude (nT).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SphericalField {
    pub b_r_nT: Vec<f64>,
    pub b_theta_nT: Vec<f64>,
    pub b_phi_nT: Vec<f64>,
}

fn packed_offset(n: usize) -> usize {
    n * (n + 1) / 2
}

/// The Schmidt recursions' factors: along a column (m < n)
/// `P(n,m) = a cos(t) P(n-1,m) - b P(n-2,m)`, `a = (2n-1)/sqrt(n²-m²)`,
/// `b = sqrt(((n-1)²-m²)/(n²-m²))`; on the diagonal `P(n,n) = k sin(t) P(n-1,n-1)`,
/// `k(1) = 1`, `k(n) = sqrt((2n-1)/(2n))`. Packed as the coefficients.
struct Recursion {
    a: Vec<f64>,
    b: Vec<f64>,
    k: Vec<f64>,
}

impl Recursion {
    fn new(nmax: usize) -> Self {
        let size = packed_offset(nmax + 1);
        let (mut a, mut b) = (vec![0.0; size], vec![0.0; size]);
        let mut k = vec![1.0; nmax + 1];
        for n in 1..=nmax {
            let nf = n as f64;
            for m in 0..n {
                let mf = m as f64;
                let across = (n * n) as f64 - mf * mf;
                a[packed_offset(n) + m] = (2 * n - 1) as f64 / across.sqrt();
                b[packed_offset(n) + m] = ((((n - 1) * (n - 1)) as f64 - mf * mf) / across).sqrt();
            }
            if n >= 2 {
                k[n] = ((2.0 * nf - 1.0) / (2.0 * nf)).sqrt();
            }
        }
        Self { a, b, k }
    }
}

/// The first of `arrays` (name, length) whose length is not `expected`, as an error.
fn same_length(
    arrays: &[(&'static str, usize)],
    expected: usize,
    what: impl Fn() -> String,
) -> Result<(), SynthesisError> {
    match arrays.iter().find(|(_, len)| *len != expected) {
        Some(&(name, len)) => Err(SynthesisError::Length {
            name,
            len,
            expected: what(),
        }),
        None => Ok(()),
    }
}

fn check(coefficients: &Coefficients<'_>, points: &Points<'_>) -> Result<usize, SynthesisError> {
    let nmax = coefficients.nmax;
    if !(1..=MAX_DEGREE).contains(&nmax) {
        return Err(SynthesisError::Degree(nmax));
    }
    let packed = packed_offset(nmax + 1);
    let c = coefficients;
    same_length(
        &[
            ("g_start_nT", c.g_start_nT.len()),
            ("g_slope_nT_yr", c.g_slope_nT_yr.len()),
            ("h_start_nT", c.h_start_nT.len()),
            ("h_slope_nT_yr", c.h_slope_nT_yr.len()),
        ],
        packed,
        || format!("{packed}, the packed (n, m) of degrees 0 ..= {nmax}"),
    )?;
    let count = points.radius_km.len();
    same_length(
        &[
            ("cos_colatitude", points.cos_colatitude.len()),
            ("sin_colatitude", points.sin_colatitude.len()),
            ("cos_longitude", points.cos_longitude.len()),
            ("sin_longitude", points.sin_longitude.len()),
        ],
        count,
        || format!("{count}, one per radius"),
    )?;
    if points.dt_yr.len() != 1 {
        same_length(&[("dt_yr", points.dt_yr.len())], count, || {
            format!("{count}, one per radius, or 1 for all")
        })?;
    }
    Ok(count)
}

/// One point's recursion buffers, reused from point to point: cos(mφ), sin(mφ), and P,
/// dP/dθ and Q = P / sin θ (run through the same recursion from Q(1,1) = 1, exact at the
/// poles) of degrees n, n-1 and n-2 in rotating slots, orders 0 ..= n; the orders above a
/// degree must be zero, which `reset` restores.
struct Workspace {
    cos_m: Vec<f64>,
    sin_m: Vec<f64>,
    p: [Vec<f64>; 3],
    dp: [Vec<f64>; 3],
    q: [Vec<f64>; 3],
}

impl Workspace {
    fn new(nmax: usize) -> Self {
        let row = || vec![0.0; nmax + 1];
        Self {
            cos_m: row(),
            sin_m: row(),
            p: [row(), row(), row()],
            dp: [row(), row(), row()],
            q: [row(), row(), row()],
        }
    }

    fn reset(&mut self) {
        for row in [&mut self.cos_m, &mut self.sin_m]
            .into_iter()
            .chain(self.p.iter_mut())
            .chain(self.dp.iter_mut())
            .chain(self.q.iter_mut())
        {
            row.fill(0.0);
        }
    }
}

/// What one degree adds at one point: the sums over m of `(g cos mφ + h sin mφ) P`, of the
/// same with dP/dθ, and of `m (g sin mφ - h cos mφ) P / sin θ`.
struct DegreeSums {
    potential: f64,
    theta: f64,
    phi: f64,
}

/// Runs the Legendre recursion of one point through every degree and hands each degree's
/// sums to `take(n, sums)`.
#[allow(clippy::too_many_arguments)]
fn for_each_degree(
    recursion: &Recursion,
    work: &mut Workspace,
    coefficients: &Coefficients<'_>,
    cos_t: f64,
    sin_t: f64,
    cos_p: f64,
    sin_p: f64,
    dt_yr: f64,
    mut take: impl FnMut(usize, DegreeSums),
) {
    let size = coefficients.nmax + 1;
    work.reset();
    let Workspace {
        cos_m,
        sin_m,
        p,
        dp,
        q,
    } = work;
    // cos(mφ), sin(mφ) by the angle-sum rule.
    cos_m[0] = 1.0;
    cos_m[1] = cos_p;
    sin_m[1] = sin_p;
    for m in 2..size {
        cos_m[m] = cos_m[m - 1] * cos_p - sin_m[m - 1] * sin_p;
        sin_m[m] = sin_m[m - 1] * cos_p + cos_m[m - 1] * sin_p;
    }
    p[0][0] = 1.0;
    for n in 1..size {
        let (now, one, two) = (n % 3, (n - 1) % 3, (n + 1) % 3); // two: (n - 2) mod 3
        let row = packed_offset(n);
        for m in 0..n {
            let (an, bn) = (recursion.a[row + m], recursion.b[row + m]);
            let a_cos = an * cos_t;
            let minus_p = bn * p[two][m];
            let minus_dp = bn * dp[two][m] + (an * sin_t) * p[one][m];
            let minus_q = bn * q[two][m];
            p[now][m] = a_cos * p[one][m] - minus_p;
            dp[now][m] = a_cos * dp[one][m] - minus_dp;
            q[now][m] = a_cos * q[one][m] - minus_q;
        }
        let (k, p_diagonal) = (recursion.k[n], p[one][n - 1]);
        p[now][n] = k * sin_t * p_diagonal;
        dp[now][n] = k * (cos_t * p_diagonal + sin_t * dp[one][n - 1]);
        q[now][n] = if n == 1 {
            1.0
        } else {
            k * sin_t * q[one][n - 1]
        };
        let mut sums = DegreeSums {
            potential: 0.0,
            theta: 0.0,
            phi: 0.0,
        };
        for m in 0..=n {
            let i = row + m;
            let g = coefficients.g_start_nT[i] + coefficients.g_slope_nT_yr[i] * dt_yr;
            let h = coefficients.h_start_nT[i] + coefficients.h_slope_nT_yr[i] * dt_yr;
            let in_phase = g * cos_m[m] + h * sin_m[m];
            let quadrature = m as f64 * (g * sin_m[m] - h * cos_m[m]);
            sums.potential += in_phase * p[now][m];
            sums.theta += in_phase * dp[now][m];
            sums.phi += quadrature * q[now][m];
        }
        take(n, sums);
    }
}

fn dt_at(points: &Points<'_>, i: usize) -> f64 {
    points.dt_yr[if points.dt_yr.len() == 1 { 0 } else { i }]
}

/// The field `B = -grad V` at every point, in spherical components (nT).
pub fn field_spherical(
    coefficients: &Coefficients<'_>,
    points: &Points<'_>,
) -> Result<SphericalField, SynthesisError> {
    let count = check(coefficients, points)?;
    let recursion = Recursion::new(coefficients.nmax);
    let mut work = Workspace::new(coefficients.nmax);
    let mut out = SphericalField {
        b_r_nT: Vec::with_capacity(count),
        b_theta_nT: Vec::with_capacity(count),
        b_phi_nT: Vec::with_capacity(count),
    };
    for i in 0..count {
        let ratio = coefficients.reference_radius_km / points.radius_km[i];
        let mut ratio_power = ratio; // (a/r)^(n+1), raised once per degree
        let (mut b_r, mut b_theta, mut b_phi) = (0.0, 0.0, 0.0);
        for_each_degree(
            &recursion,
            &mut work,
            coefficients,
            points.cos_colatitude[i],
            points.sin_colatitude[i],
            points.cos_longitude[i],
            points.sin_longitude[i],
            dt_at(points, i),
            |n, sums| {
                ratio_power *= ratio;
                // Every component carries (a/r)^(n+2) = (a/r)^(n+1) (a/r).
                let scale = ratio_power * ratio;
                b_r += (n + 1) as f64 * scale * sums.potential;
                b_theta -= scale * sums.theta;
                b_phi += scale * sums.phi;
            },
        );
        out.b_r_nT.push(b_r);
        out.b_theta_nT.push(b_theta);
        out.b_phi_nT.push(b_phi);
    }
    Ok(out)
}

/// The potential `V` (nT km) at every point.
pub fn potential(
    coefficients: &Coefficients<'_>,
    points: &Points<'_>,
) -> Result<Vec<f64>, SynthesisError> {
    let count = check(coefficients, points)?;
    let recursion = Recursion::new(coefficients.nmax);
    let mut work = Workspace::new(coefficients.nmax);
    let mut out = Vec::with_capacity(count);
    for i in 0..count {
        let ratio = coefficients.reference_radius_km / points.radius_km[i];
        let mut ratio_power = ratio;
        let mut v_sum = 0.0;
        for_each_degree(
            &recursion,
            &mut work,
            coefficients,
            points.cos_colatitude[i],
            points.sin_colatitude[i],
            points.cos_longitude[i],
            points.sin_longitude[i],
            dt_at(points, i),
            |_, sums| {
                ratio_power *= ratio;
                v_sum += ratio_power * sums.potential;
            },
        );
        out.push(coefficients.reference_radius_km * v_sum);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A centred dipole, g(1,0) = -30 000 nT alone: on the reference sphere's equator the
    /// field is 30 000 nT northward (b_theta = -30 000, towards decreasing colatitude), at the
    /// north pole 60 000 nT downward (b_r = -60 000), and the potential is
    /// a g10 cos θ (a/r)².
    #[test]
    fn a_centred_dipole_has_its_closed_form() {
        let nmax = 2;
        let mut g = vec![0.0; packed_offset(nmax + 1)];
        g[packed_offset(1)] = -30_000.0;
        let zeros = vec![0.0; g.len()];
        let coefficients = Coefficients {
            nmax,
            reference_radius_km: 6371.2,
            g_start_nT: &g,
            g_slope_nT_yr: &zeros,
            h_start_nT: &zeros,
            h_slope_nT_yr: &zeros,
        };
        let points = Points {
            radius_km: &[6371.2, 6371.2, 2.0 * 6371.2],
            cos_colatitude: &[0.0, 1.0, 0.5],
            sin_colatitude: &[1.0, 0.0, 0.75_f64.sqrt()],
            cos_longitude: &[1.0, 1.0, 0.0],
            sin_longitude: &[0.0, 0.0, 1.0],
            dt_yr: &[0.0],
        };
        let field = field_spherical(&coefficients, &points).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9 * b.abs().max(1.0);
        assert!(close(field.b_theta_nT[0], -30_000.0), "{:?}", field);
        assert!(close(field.b_r_nT[0], 0.0) && close(field.b_phi_nT[0], 0.0));
        assert!(close(field.b_r_nT[1], -60_000.0), "{:?}", field);
        let v = potential(&coefficients, &points).unwrap();
        assert!(close(v[2], 6371.2 * -30_000.0 * 0.5 * 0.25), "{v:?}");
    }

    #[test]
    fn lengths_and_degrees_are_checked() {
        let g = vec![0.0; packed_offset(3)];
        let coefficients = Coefficients {
            nmax: 2,
            reference_radius_km: 6371.2,
            g_start_nT: &g,
            g_slope_nT_yr: &g,
            h_start_nT: &g,
            h_slope_nT_yr: &g[..2],
        };
        let points = Points {
            radius_km: &[7000.0],
            cos_colatitude: &[1.0],
            sin_colatitude: &[0.0],
            cos_longitude: &[1.0],
            sin_longitude: &[0.0],
            dt_yr: &[0.0],
        };
        let error = field_spherical(&coefficients, &points).unwrap_err();
        assert_eq!(
            error.to_string(),
            "h_slope_nT_yr has 2 entries; expected 6, the packed (n, m) of degrees 0 ..= 2"
        );
        let no_degree = Coefficients {
            nmax: 0,
            ..coefficients
        };
        assert_eq!(
            field_spherical(&no_degree, &points).unwrap_err(),
            SynthesisError::Degree(0)
        );
    }
}
