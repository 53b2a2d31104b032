//! `[reward.gait]` (eq. C7) through the whole environment: it adds exactly w_g times the
//! feet on the prior's stance schedule, and the open-loop trot prior's own contacts keep
//! that schedule far better than the schedule half a cycle off.

use super::Go1Env;
use common::config::{Config, GaitReward, workspace_root};
use common::prior::TrotPrior;

fn config(gait: Option<GaitReward>) -> Config {
    let mut c = Config::load(&workspace_root().join("configs/residual_trpo.toml")).unwrap();
    c.reward.gait = gait;
    c
}

#[test]
fn the_gait_term_adds_the_feet_on_schedule_and_the_open_loop_trot_keeps_it() {
    let w = 0.8;
    let cfg = config(Some(GaitReward { weight: w }));
    let mut with = Go1Env::new(&cfg, 4).unwrap();
    let mut without = Go1Env::new(&config(None), 4).unwrap();
    let prior = TrotPrior::new(&cfg.prior);
    let (mut on, mut off, mut feet) = (0usize, 0usize, 0usize);
    for _ in 0..400 {
        let phi = prior.phase(with.time());
        let (a, b) = (with.step(&[0.0; 12]), without.step(&[0.0; 12]));
        // the reward does not move the robot
        assert_eq!(with.base_position(), without.base_position());
        let contacts = with.foot_contacts();
        let stance = prior.stance(phi);
        let matching = stance.iter().zip(&contacts).filter(|(s, c)| s == c).count();
        let expected = b.reward + w * matching as f64 / 4.0;
        assert!(
            (a.reward - expected).abs() < 1e-12,
            "{} vs {expected}",
            a.reward
        );
        let opposite = prior.stance(phi + std::f64::consts::PI);
        on += matching;
        off += opposite
            .iter()
            .zip(&contacts)
            .filter(|(s, c)| s == c)
            .count();
        feet += 4;
        assert!(!a.terminated, "the prior alone stands");
    }
    let (on, off) = (on as f64 / feet as f64, off as f64 / feet as f64);
    // measured: 0.78 and 0.22
    assert!(
        on > 0.7 && off < 0.3,
        "on schedule {on:.3}, half a cycle off {off:.3}"
    );
}
