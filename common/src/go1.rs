//! The robot's numbers that both sides of the system use, one definition each: the home
//! pose, the joint ranges, the torque limits and the layout of the state vector (Sec. IV-B).
//! The simulator (`actor`) acts on them; the learner's export writes them into policy.json.

use std::ops::Range;

/// Home pose of each leg: hip, thigh, calf (rad). Also the default neutral positions of
/// the gait prior (`prior.neutral`).
pub const HOME_LEG: [f64; 3] = [0.0, 0.9, -1.8];
/// Trunk height at reset (m).
pub const HOME_HEIGHT: f64 = 0.27;

/// Joint ranges per joint of a leg (abduction, hip, knee), in rad.
pub const JOINT_RANGES: [(f64, f64); 3] = [(-0.863, 0.863), (-0.686, 4.501), (-2.818, -0.888)];

/// Torque limits per joint of a leg: abduction, hip (thigh), knee (calf), in N·m.
pub const TORQUE_LIMITS: [f64; 3] = [23.7, 23.7, 35.55];

/// The state vector, 34 values in this order: base orientation quaternion (4, w x y z),
/// base linear velocity (3) and angular velocity (3) in the body frame, joint positions
/// (12), joint velocities (12); legs FR, FL, RR, RL and joints hip, thigh, calf. With the
/// phase option, sin φ and cos φ of the prior phase follow (2 more).
pub mod obs {
    use super::Range;
    pub const QUAT: Range<usize> = 0..4;
    pub const LIN_VEL: Range<usize> = 4..7;
    pub const ANG_VEL: Range<usize> = 7..10;
    pub const JOINT_POS: Range<usize> = 10..22;
    pub const JOINT_VEL: Range<usize> = 22..34;
    pub const PHASE: Range<usize> = 34..36;
}
