//! Loading our Go1 MJCF and applying the experiment's simulation settings to it.

use common::config::{ContactModel, SimConfig};
use mujoco_rs::mujoco_c::mjtCone;
use mujoco_rs::prelude::*;
use std::path::{Path, PathBuf};

/// Why the environment could not be built from its model file.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("model {}: cannot load: {message}", path.display())]
    Load { path: PathBuf, message: String },
    #[error("model {}: no {kind} named `{name}`", path.display())]
    Missing {
        path: PathBuf,
        kind: &'static str,
        name: &'static str,
    },
    #[error("model {}: {message}", path.display())]
    Terrain { path: PathBuf, message: String },
    #[error(
        "model {}: expected a free-floating 12-joint quadruped (nq 19, nv 18, nu 12)",
        path.display()
    )]
    Shape { path: PathBuf },
}

/// Indices into the compiled model that the environment needs every step.
#[derive(Debug, Clone)]
pub(crate) struct Go1Indices {
    pub(crate) floor_geom: i32,
    /// Body id of the trunk: a contact of any of its geoms with the floor is a fall.
    pub(crate) trunk_body: i32,
    /// Foot geoms in the order FR, FL, RR, RL.
    pub(crate) foot_geoms: [i32; 4],
}

/// Load the scene and apply timestep, gravity, contact model, solver iterations and
/// friction from the config (so one MJCF serves every experiment).
pub(crate) fn load_go1(path: &Path, sim: &SimConfig) -> Result<(MjModel, Go1Indices), EnvError> {
    super::mujoco_log::install();
    let mut model = MjModel::from_xml(path).map_err(|e| EnvError::Load {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let missing = |kind, name| EnvError::Missing {
        path: path.to_path_buf(),
        kind,
        name,
    };
    let geom = |m: &MjModel, name: &'static str| -> Result<i32, EnvError> {
        m.name_to_id(MjtObjBase::mjOBJ_GEOM, name)
            .map(|i| i as i32)
            .ok_or_else(|| missing("geom", name))
    };
    let floor_geom = geom(&model, "floor")?;
    let foot_geoms = [
        geom(&model, "FR_foot")?,
        geom(&model, "FL_foot")?,
        geom(&model, "RR_foot")?,
        geom(&model, "RL_foot")?,
    ];
    let trunk_body = model
        .name_to_id(MjtObjBase::mjOBJ_BODY, "trunk")
        .ok_or_else(|| missing("body", "trunk"))? as i32;
    let (cone, impratio, foot_condim) = match sim.contact {
        ContactModel::Pyramidal => (mjtCone::mjCONE_PYRAMIDAL, 1.0, 3),
        ContactModel::Elliptic => (mjtCone::mjCONE_ELLIPTIC, 1.0, 3),
        ContactModel::EllipticHighImpratio => (mjtCone::mjCONE_ELLIPTIC, 100.0, 6),
    };
    // SAFETY: plain option fields of a model no MjData refers to yet.
    unsafe {
        let m = model.ffi_mut();
        m.opt.timestep = sim.timestep;
        m.opt.gravity = [0.0, 0.0, -sim.gravity];
        m.opt.cone = cone as i32;
        m.opt.impratio = impratio;
        m.opt.iterations = sim.solver_iterations as i32;
    }
    // SAFETY: condim is one of MuJoCo's valid values (3 or 6).
    unsafe {
        let condim = model.geom_condim_mut();
        for &f in &foot_geoms {
            condim[f as usize] = foot_condim;
        }
    }
    let friction = model.geom_friction_mut();
    friction[floor_geom as usize][0] = sim.friction;
    for &f in &foot_geoms {
        // feet carry priority 1, so their friction is the one used in foot-floor contacts
        friction[f as usize][0] = sim.friction;
    }
    Ok((
        model,
        Go1Indices {
            floor_geom,
            trunk_body,
            foot_geoms,
        },
    ))
}
