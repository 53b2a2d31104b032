//! Rough terrain (`[perturb.terrain]`, ours; issue 21): the rough scene's `floor` geom is the
//! heightfield `terrain`, and every reset draws its heights anew from the environment's
//! `[perturb]` generator. An episode's roughness r is uniform in `perturb.terrain.roughness_m`
//! and every grid point's height uniform in [0, r] above the plane z = 0, except within
//! [`FLAT_PAD_M`] of the start point, which stays at 0 so that the robot starts on flat ground
//! as on the flat scene. MuJoCo interpolates between grid points (triangles), so a 0.1 m grid
//! and r = 4 cm give slopes of up to about 22°.

use mujoco_rs::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Radius (m) of the flat pad around the start point (x = y = 0).
pub const FLAT_PAD_M: f64 = 0.6;

/// Where the floor's heightfield lies in the compiled model.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Heightfield {
    adr: usize,
    nrow: usize,
    ncol: usize,
    /// World x, y of grid point (0, 0) (the field's lower-left corner).
    corner: [f64; 2],
    /// Grid spacing along x (columns) and y (rows), m.
    spacing: [f64; 2],
    /// Height of a data value of 1, m (the hfield's `size[2]`).
    z_top: f64,
}

impl Heightfield {
    /// The heightfield of geom `floor`, or `None` when the floor is not a heightfield.
    pub(crate) fn of_floor(model: &MjModel, floor: i32) -> Option<Self> {
        let g = floor as usize;
        if model.geom_type()[g] != MjtGeomBase::mjGEOM_HFIELD {
            return None;
        }
        let h = usize::try_from(model.geom_dataid()[g]).ok()?;
        let (nrow, ncol) = (
            model.hfield_nrow()[h] as usize,
            model.hfield_ncol()[h] as usize,
        );
        let size = model.hfield_size()[h];
        let pos = model.geom_pos()[g];
        Some(Self {
            adr: model.hfield_adr()[h] as usize,
            nrow,
            ncol,
            corner: [pos[0] - size[0], pos[1] - size[1]],
            spacing: [
                2.0 * size[0] / (ncol - 1) as f64,
                2.0 * size[1] / (nrow - 1) as f64,
            ],
            z_top: size[2],
        })
    }

    /// The tallest terrain this field can hold, m.
    pub(crate) fn z_top(&self) -> f64 {
        self.z_top
    }

    /// World x, y of grid point (row, col).
    fn point(&self, row: usize, col: usize) -> [f64; 2] {
        [
            self.corner[0] + col as f64 * self.spacing[0],
            self.corner[1] + row as f64 * self.spacing[1],
        ]
    }

    /// Draw the heights of an episode of roughness `r` (m, at most [`Heightfield::z_top`]):
    /// row by row, one uniform draw per grid point outside the flat pad.
    pub(crate) fn fill(&self, model: &mut MjModel, r: f64, rng: &mut ChaCha8Rng) {
        let scale = (r / self.z_top) as f32;
        let data = &mut model.hfield_data_mut()[self.adr..self.adr + self.nrow * self.ncol];
        for row in 0..self.nrow {
            for col in 0..self.ncol {
                let [x, y] = self.point(row, col);
                let u: f32 = rng.random();
                data[row * self.ncol + col] = if x.hypot(y) < FLAT_PAD_M {
                    0.0
                } else {
                    u * scale
                };
            }
        }
    }

    /// The terrain's height (m) at grid point (row, col).
    #[cfg(test)]
    pub(crate) fn height(&self, model: &MjModel, row: usize, col: usize) -> f64 {
        model.hfield_data()[self.adr + row * self.ncol + col] as f64 * self.z_top
    }

    /// Every grid point's height (m), row by row.
    #[cfg(test)]
    pub(crate) fn heights(&self, model: &MjModel) -> Vec<f64> {
        (0..self.nrow * self.ncol)
            .map(|i| model.hfield_data()[self.adr + i] as f64 * self.z_top)
            .collect()
    }

    /// The grid point nearest to world (x, y), if it lies on the field.
    #[cfg(test)]
    pub(crate) fn nearest(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let col = ((x - self.corner[0]) / self.spacing[0]).round();
        let row = ((y - self.corner[1]) / self.spacing[1]).round();
        let inside = |v: f64, n: usize| v >= 0.0 && v < n as f64;
        (inside(row, self.nrow) && inside(col, self.ncol)).then_some((row as usize, col as usize))
    }
}
