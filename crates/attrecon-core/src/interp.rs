//! Interpolation of time-major tables on a uniform grid, and the environment grid the truth
//! dynamics read.
//!
//! The grid is `t_k = t0_s + k step_s`, `k = 0 .. len - 1`. Between `t_k` and `t_{k+1}`, with
//! `s = (t - t_k) / step_s` and `h = step_s`, a smooth quantity is the cubic Hermite polynomial
//! through the values and rates at both ends:
//!
//! `f(t) = h00(s) f_k + h10(s) fdot_k + h01(s) f_{k+1} + h11(s) fdot_{k+1}`,
//! `h00 = 2s^3 - 3s^2 + 1`, `h10 = (s^3 - 2s^2 + s) h`, `h01 = -2s^3 + 3s^2`, `h11 = (s^3 - s^2) h`.
//!
//! This is the scheme of the Python environment table (`attrecon.environment.table`), down to
//! the choice of interval (`k = floor((t - t0_s) / step_s)`, clamped to `0 .. len - 2`), so both
//! sides return the same numbers for the same grid. A quantity with kinks (the illuminated
//! fraction at the shadow contacts) is interpolated linearly instead: a cubic would overshoot
//! the kinks and leave [0, 1].
//!
//! Queries outside `[t0_s, t_last_s]` are refused with [`InterpError::OutsideGrid`], except for
//! a slack of [`GRID_SLACK_S`] (the Python table's), so a stage time that rounds one ulp past
//! the end of the grid is not an error.

// Unit symbols keep their case in names (`b_gcrs_nT`), as docs/conventions.md asks.
#![allow(non_snake_case)]

use nalgebra::Vector3;
use std::fmt;

/// How far (s) outside the grid a query is still accepted and clamped onto it; the Python
/// environment table uses the same 1 ns.
pub const GRID_SLACK_S: f64 = 1e-9;

/// Why a grid could not be built or queried.
#[derive(Clone, Debug, PartialEq)]
pub enum InterpError {
    /// The step is not a positive finite number, the start is not finite, or there are fewer
    /// than two points.
    BadGrid { t0_s: f64, step_s: f64, len: usize },
    /// A column does not have one row per grid point.
    LengthMismatch {
        name: &'static str,
        len: usize,
        expected: usize,
    },
    /// A column holds NaN or an infinity.
    NonFinite { name: &'static str, index: usize },
    /// A finite value outside its physical range (a negative density, a lit fraction above 1).
    OutOfRange {
        name: &'static str,
        index: usize,
        value: f64,
        expected: &'static str,
    },
    /// A query time outside the grid (or NaN).
    OutsideGrid { t_s: f64, start_s: f64, end_s: f64 },
}

impl fmt::Display for InterpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InterpError::BadGrid { t0_s, step_s, len } => write!(
                f,
                "the grid has t0_s = {t0_s}, step_s = {step_s} and {len} points; expected a \
                 finite t0_s, a positive finite step_s and at least 2 points"
            ),
            InterpError::LengthMismatch {
                name,
                len,
                expected,
            } => write!(
                f,
                "{name} has {len} rows; expected {expected}, one per grid point"
            ),
            InterpError::NonFinite { name, index } => write!(
                f,
                "{name}[{index}] is not finite; expected finite numbers on every grid row"
            ),
            InterpError::OutOfRange {
                name,
                index,
                value,
                expected,
            } => write!(f, "{name}[{index}] is {value}; expected {expected}"),
            InterpError::OutsideGrid {
                t_s,
                start_s,
                end_s,
            } => write!(
                f,
                "time {t_s} s is outside the environment grid; expected {start_s} <= t <= \
                 {end_s} s"
            ),
        }
    }
}

impl std::error::Error for InterpError {}

/// The cubic Hermite basis `[h00, h10, h01, h11]` at `s` in [0, 1], the rate weights already
/// multiplied by `step_s`.
pub fn hermite_basis(s: f64, step_s: f64) -> [f64; 4] {
    let s2 = s * s;
    let s3 = s2 * s;
    [
        2.0 * s3 - 3.0 * s2 + 1.0,
        (s3 - 2.0 * s2 + s) * step_s,
        -2.0 * s3 + 3.0 * s2,
        (s3 - s2) * step_s,
    ]
}

/// Where a time falls on a grid: interval `k` (between points `k` and `k + 1`), the fraction
/// `s` of the interval, and the Hermite basis there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridPoint {
    pub k: usize,
    pub s: f64,
    pub hermite: [f64; 4],
}

/// A uniform time grid `t_k = t0_s + k step_s`, `k = 0 .. len - 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UniformGrid {
    t0_s: f64,
    step_s: f64,
    len: usize,
}

impl UniformGrid {
    pub fn new(t0_s: f64, step_s: f64, len: usize) -> Result<Self, InterpError> {
        if !(t0_s.is_finite() && step_s > 0.0 && step_s.is_finite()) || len < 2 {
            return Err(InterpError::BadGrid { t0_s, step_s, len });
        }
        Ok(Self { t0_s, step_s, len })
    }

    pub fn t0_s(&self) -> f64 {
        self.t0_s
    }

    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: a grid has at least two points (clippy asks for it beside `len`).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The last grid time, computed as numpy computes `t0_s + step_s * arange(len)`.
    pub fn t_last_s(&self) -> f64 {
        self.t0_s + self.step_s * (self.len - 1) as f64
    }

    /// True when `t_s` can be queried (inside the grid, with the [`GRID_SLACK_S`] slack).
    pub fn contains(&self, t_s: f64) -> bool {
        t_s >= self.t0_s - GRID_SLACK_S && t_s <= self.t_last_s() + GRID_SLACK_S
    }

    /// The interval, fraction and Hermite basis at `t_s`; an error outside the grid or for NaN.
    pub fn locate(&self, t_s: f64) -> Result<GridPoint, InterpError> {
        if !self.contains(t_s) {
            return Err(InterpError::OutsideGrid {
                t_s,
                start_s: self.t0_s,
                end_s: self.t_last_s(),
            });
        }
        let x = (t_s - self.t0_s) / self.step_s;
        // Same interval choice as the Python table: floor, clamped so k + 1 exists; the last
        // point belongs to the last interval (s = 1 there). For x >= 0 the cast truncates,
        // which is the floor, and a slack-negative x clamps to 0 either way: no libm call.
        let k = (x.max(0.0) as usize).min(self.len - 2);
        let s = x - k as f64;
        Ok(GridPoint {
            k,
            s,
            hermite: hermite_basis(s, self.step_s),
        })
    }

    /// Checks that a column has one row per grid point and only finite numbers.
    fn check_column<const D: usize>(
        &self,
        name: &'static str,
        rows: &[[f64; D]],
    ) -> Result<(), InterpError> {
        if rows.len() != self.len {
            return Err(InterpError::LengthMismatch {
                name,
                len: rows.len(),
                expected: self.len,
            });
        }
        match rows.iter().position(|r| r.iter().any(|v| !v.is_finite())) {
            Some(index) => Err(InterpError::NonFinite { name, index }),
            None => Ok(()),
        }
    }
}

/// A `D`-dimensional quantity and its time derivative on a grid, for Hermite interpolation.
#[derive(Clone, Debug, PartialEq)]
pub struct HermiteColumn<const D: usize> {
    values: Vec<[f64; D]>,
    rates: Vec<[f64; D]>,
}

impl<const D: usize> HermiteColumn<D> {
    /// `values` and `rates` (per second), one row per point of `grid`, all finite. The names
    /// appear in error messages.
    pub fn new(
        grid: &UniformGrid,
        names: (&'static str, &'static str),
        values: Vec<[f64; D]>,
        rates: Vec<[f64; D]>,
    ) -> Result<Self, InterpError> {
        grid.check_column(names.0, &values)?;
        grid.check_column(names.1, &rates)?;
        Ok(Self { values, rates })
    }

    /// The interpolated value at a grid point located on the grid this column was built for
    /// (a point from a longer grid would index past the end).
    #[inline]
    pub fn at(&self, p: &GridPoint) -> [f64; D] {
        let [h00, h10, h01, h11] = p.hermite;
        let (f0, d0) = (&self.values[p.k], &self.rates[p.k]);
        let (f1, d1) = (&self.values[p.k + 1], &self.rates[p.k + 1]);
        std::array::from_fn(|i| h00 * f0[i] + h10 * d0[i] + h01 * f1[i] + h11 * d1[i])
    }
}

/// A scalar on a grid, interpolated linearly (for quantities with kinks).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearColumn {
    values: Vec<f64>,
}

impl LinearColumn {
    pub fn new(
        grid: &UniformGrid,
        name: &'static str,
        values: Vec<f64>,
    ) -> Result<Self, InterpError> {
        let rows: Vec<[f64; 1]> = values.iter().map(|v| [*v]).collect();
        grid.check_column(name, &rows)?;
        Ok(Self { values })
    }

    /// The interpolated value at a grid point located on the grid this column was built for.
    pub fn at(&self, p: &GridPoint) -> f64 {
        let (f0, f1) = (self.values[p.k], self.values[p.k + 1]);
        f0 + p.s * (f1 - f0)
    }
}

/// The environment columns, one row per grid point, as the Python table produces them.
///
/// `v_air_gcrs_km_s` is the velocity relative to the co-rotating atmosphere, `v - ω_E x r`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnvironmentColumns {
    pub r_gcrs_km: Vec<[f64; 3]>,
    pub v_gcrs_km_s: Vec<[f64; 3]>,
    pub a_gcrs_km_s2: Vec<[f64; 3]>,
    pub v_air_gcrs_km_s: Vec<[f64; 3]>,
    pub v_air_rate_gcrs_km_s2: Vec<[f64; 3]>,
    pub b_gcrs_nT: Vec<[f64; 3]>,
    pub b_rate_gcrs_nT_s: Vec<[f64; 3]>,
    pub density_kg_m3: Vec<f64>,
    pub density_rate_kg_m3_s: Vec<f64>,
    /// Fraction of the solar disc visible, in [0, 1]; interpolated linearly.
    pub illuminated_fraction: Vec<f64>,
}

/// The environment at one time, in the units of the table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvironmentSample {
    pub r_gcrs_km: Vector3<f64>,
    pub v_air_gcrs_km_s: Vector3<f64>,
    pub b_gcrs_nT: Vector3<f64>,
    pub density_kg_m3: f64,
    pub illuminated_fraction: f64,
}

/// Time-only quantities on one uniform grid: position (with velocity as its rate), velocity
/// (with acceleration), air-relative velocity, geomagnetic field and density (each with its
/// rate) by Hermite interpolation; the illuminated fraction linearly.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvironmentGrid {
    grid: UniformGrid,
    position: HermiteColumn<3>,
    velocity: HermiteColumn<3>,
    air_velocity: HermiteColumn<3>,
    field: HermiteColumn<3>,
    density: HermiteColumn<1>,
    illuminated_fraction: LinearColumn,
}

fn scalars_as_rows(values: Vec<f64>) -> Vec<[f64; 1]> {
    values.into_iter().map(|v| [v]).collect()
}

impl EnvironmentGrid {
    /// Checks every column against the grid (length, finiteness) and that the illuminated
    /// fraction is in [0, 1] and the density non-negative.
    pub fn new(grid: UniformGrid, columns: EnvironmentColumns) -> Result<Self, InterpError> {
        let ranges = [
            ("density_kg_m3", &columns.density_kg_m3, "a density >= 0"),
            (
                "illuminated_fraction",
                &columns.illuminated_fraction,
                "a fraction in [0, 1]",
            ),
        ];
        for (name, values, expected) in ranges {
            let upper = if name == "density_kg_m3" {
                f64::INFINITY
            } else {
                1.0
            };
            // NaN is left to the finiteness check of the column, which names it as such.
            if let Some(index) = values
                .iter()
                .position(|v| v.is_finite() && !(*v >= 0.0 && *v <= upper))
            {
                return Err(InterpError::OutOfRange {
                    name,
                    index,
                    value: values[index],
                    expected,
                });
            }
        }
        let position = HermiteColumn::new(
            &grid,
            ("r_gcrs_km", "v_gcrs_km_s"),
            columns.r_gcrs_km,
            columns.v_gcrs_km_s.clone(),
        )?;
        let velocity = HermiteColumn::new(
            &grid,
            ("v_gcrs_km_s", "a_gcrs_km_s2"),
            columns.v_gcrs_km_s,
            columns.a_gcrs_km_s2,
        )?;
        let air_velocity = HermiteColumn::new(
            &grid,
            ("v_air_gcrs_km_s", "v_air_rate_gcrs_km_s2"),
            columns.v_air_gcrs_km_s,
            columns.v_air_rate_gcrs_km_s2,
        )?;
        let field = HermiteColumn::new(
            &grid,
            ("b_gcrs_nT", "b_rate_gcrs_nT_s"),
            columns.b_gcrs_nT,
            columns.b_rate_gcrs_nT_s,
        )?;
        let density = HermiteColumn::new(
            &grid,
            ("density_kg_m3", "density_rate_kg_m3_s"),
            scalars_as_rows(columns.density_kg_m3),
            scalars_as_rows(columns.density_rate_kg_m3_s),
        )?;
        let illuminated_fraction =
            LinearColumn::new(&grid, "illuminated_fraction", columns.illuminated_fraction)?;
        Ok(Self {
            grid,
            position,
            velocity,
            air_velocity,
            field,
            density,
            illuminated_fraction,
        })
    }

    pub fn grid(&self) -> &UniformGrid {
        &self.grid
    }

    /// Everything the torque models need at `t_s`.
    pub fn sample(&self, t_s: f64) -> Result<EnvironmentSample, InterpError> {
        let p = self.grid.locate(t_s)?;
        Ok(EnvironmentSample {
            r_gcrs_km: Vector3::from(self.position.at(&p)),
            v_air_gcrs_km_s: Vector3::from(self.air_velocity.at(&p)),
            b_gcrs_nT: Vector3::from(self.field.at(&p)),
            // The cubic may dip a hair below zero between two near-zero samples high up.
            density_kg_m3: self.density.at(&p)[0].max(0.0),
            illuminated_fraction: self.illuminated_fraction.at(&p),
        })
    }

    /// Interpolated position and velocity at `t_s` (velocity from the acceleration column).
    pub fn position_velocity(&self, t_s: f64) -> Result<(Vector3<f64>, Vector3<f64>), InterpError> {
        let p = self.grid.locate(t_s)?;
        Ok((
            Vector3::from(self.position.at(&p)),
            Vector3::from(self.velocity.at(&p)),
        ))
    }
}
