include!("../scripts/mujoco_rpath.rs");

fn main() {
    mujoco_rpath();
}
