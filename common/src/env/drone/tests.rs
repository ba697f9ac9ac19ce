use super::*;
use crate::env::{Action, Env};

const STAND: usize = 0;
const LEFT: usize = 1;
const RIGHT: usize = 2;
const DOWN: usize = 3;
const UP: usize = 4;

fn fixed(drones: &[usize], targets: &[usize]) -> DroneParams {
    DroneParams {
        drones: drones.len() / 2,
        targets: targets.len() / 2,
        fixed_starts: drones.to_vec(),
        fixed_targets: targets.to_vec(),
        ..DroneParams::default()
    }
}

#[test]
fn reveal_window_is_the_3x3_around_the_drone_and_grows_as_it_moves() {
    let mut w = DroneSwarm::new(fixed(&[2, 2], &[5, 5])).unwrap();
    w.reset(Some(0));
    let g = 6;
    let seen = |w: &DroneSwarm, y: usize, x: usize| w.known_map(0)[y * g + x] == w.real_map()[y * g + x];
    for y in 0..g {
        for x in 0..g {
            let inside = (1..=3).contains(&y) && (1..=3).contains(&x);
            assert_eq!(seen(&w, y, x), inside, "cell ({y},{x}) after reset");
            if !inside {
                assert_eq!(w.known_map(0)[y * g + x], 1.0);
            }
        }
    }
    let mut r = [0.0];
    w.step(&[RIGHT], &mut r).unwrap();
    assert!(seen(&w, 1, 4) && seen(&w, 3, 4), "the new column is revealed");
    assert!(seen(&w, 1, 1), "what was seen stays known");
    assert!(!seen(&w, 0, 2) && !seen(&w, 2, 5));
    // Radius 2: a 5x5 window.
    let mut p = fixed(&[2, 2], &[5, 5]);
    p.reveal_radius = 2;
    let mut w = DroneSwarm::new(p).unwrap();
    w.reset(Some(0));
    assert!(seen(&w, 0, 0) && seen(&w, 4, 4) && !seen(&w, 5, 5));
}

#[test]
fn leaving_the_grid_costs_one_and_the_drone_stays() {
    let mut w = DroneSwarm::new(fixed(&[0, 0], &[5, 5])).unwrap();
    w.reset(Some(0));
    let mut r = [0.0];
    for a in [LEFT, UP] {
        w.step(&[a], &mut r).unwrap();
        assert_eq!(r[0], -1.0);
        assert_eq!(w.positions()[0], (0, 0));
    }
    w.step(&[DOWN], &mut r).unwrap();
    assert_eq!((r[0], w.positions()[0]), (0.0, (1, 0)));
    let mut w = DroneSwarm::new(fixed(&[5, 5], &[0, 0])).unwrap();
    w.reset(Some(0));
    for a in [RIGHT, DOWN] {
        w.step(&[a], &mut r).unwrap();
        assert_eq!((r[0], w.positions()[0]), (-1.0, (5, 5)));
    }
}

#[test]
fn single_drone_is_rewarded_only_on_the_highest_centre() {
    let mut p = fixed(&[2, 1], &[2, 0, 2, 4]);
    p.peaks = vec![0.4, 0.8];
    let mut w = DroneSwarm::new(p.clone()).unwrap();
    w.reset(Some(0));
    let mut r = [0.0];
    w.step(&[LEFT], &mut r).unwrap();
    assert_eq!(r[0], 0.0, "the low peak at (2,0) does not count");
    assert!(!w.success());
    for _ in 0..4 {
        w.step(&[RIGHT], &mut r).unwrap();
    }
    assert_eq!(w.positions()[0], (2, 4));
    assert_eq!(r[0], 1.0);
    assert!(w.success());
    w.step(&[STAND], &mut r).unwrap();
    assert_eq!(r[0], 1.0, "standing on the target keeps earning");
    // Proportional rewards: the real value of the cell.
    p.proportional_reward = true;
    let mut w = DroneSwarm::new(p).unwrap();
    w.reset(Some(0));
    w.step(&[RIGHT], &mut r).unwrap();
    assert_eq!(r[0], w.real_map()[2 * 6 + 2] as f64);
    assert!(
        (w.real_map()[2 * 6 + 4] - 0.8).abs() < 1e-6,
        "a centre holds its peak"
    );
}

#[test]
fn overlap_costs_the_malus_and_distinct_targets_pay_everyone() {
    // Drones at (0,0) and (0,2), targets at (0,1) and (3,3).
    let mut w = DroneSwarm::new(fixed(&[0, 0, 0, 2], &[0, 1, 3, 3])).unwrap();
    w.reset(Some(0));
    let mut r = [0.0; 2];
    w.step(&[RIGHT, STAND], &mut r).unwrap(); // drone 0 onto the first target
    assert_eq!(r, [0.0, 0.0]);
    w.step(&[STAND, LEFT], &mut r).unwrap(); // drone 1 onto drone 0's cell
    assert_eq!(r, [-0.4, -0.4]);
    assert!(!w.success());
    // Malus is configurable.
    let mut p = fixed(&[0, 0, 0, 1], &[5, 5, 3, 3]);
    p.overlap_malus = -0.7;
    let mut w = DroneSwarm::new(p).unwrap();
    w.reset(Some(0));
    w.step(&[RIGHT, STAND], &mut r).unwrap();
    assert_eq!(r, [-0.7, -0.7]);
    // Both on distinct targets: +1 each.
    let mut w = DroneSwarm::new(fixed(&[0, 0, 3, 2], &[0, 0, 3, 3])).unwrap();
    w.reset(Some(0));
    w.step(&[STAND, STAND], &mut r).unwrap();
    assert_eq!(r, [0.0, 0.0], "drone 1 is not on a target yet");
    w.step(&[STAND, RIGHT], &mut r).unwrap();
    assert_eq!(r, [1.0, 1.0]);
    assert!(w.success());
}

#[test]
fn one_drone_moves_per_step_in_turn_unless_simultaneous() {
    let start = [1, 1, 4, 4];
    let mut w = DroneSwarm::new(fixed(&start, &[0, 0, 5, 5])).unwrap();
    w.reset(Some(0));
    let mut r = [0.0; 2];
    assert_eq!(w.movers(), 0..1);
    w.step(&[RIGHT, RIGHT], &mut r).unwrap();
    assert_eq!(w.positions(), &[(1, 2), (4, 4)], "only drone 0 moved");
    assert_eq!(w.movers(), 1..2);
    w.step(&[RIGHT, RIGHT], &mut r).unwrap();
    assert_eq!(w.positions(), &[(1, 2), (4, 5)], "then only drone 1");
    assert_eq!(w.movers(), 0..1);
    let mut p = fixed(&start, &[0, 0, 5, 5]);
    p.simultaneous = true;
    let mut w = DroneSwarm::new(p).unwrap();
    w.reset(Some(0));
    w.step(&[RIGHT, UP], &mut r).unwrap();
    assert_eq!(w.positions(), &[(1, 2), (3, 4)]);
}

#[test]
fn joint_actions_encode_and_decode_and_big_spaces_are_refused() {
    let mut out = [0usize; 3];
    for joint in 0..125 {
        decode_joint_action(joint, &mut out);
        assert!(out.iter().all(|&a| a < 5));
        assert_eq!(encode_joint_action(&out), joint);
    }
    assert_eq!(encode_joint_action(&[RIGHT, UP]), 2 + 4 * 5);
    let mut p = fixed(&[1, 1, 4, 4], &[0, 0, 5, 5]);
    p.simultaneous = true;
    let mut env = Centralized::new(p.clone()).unwrap();
    assert_eq!(env.action_space(), crate::env::Space::Discrete(25));
    let mut obs = vec![0.0; env.observation_space().flat_len()];
    assert_eq!(obs.len(), 3 * 36);
    env.reset(Some(0), &mut obs);
    env.step(Action::Discrete(encode_joint_action(&[RIGHT, UP])), &mut obs);
    assert_eq!(env.world().positions(), &[(1, 2), (3, 4)]);
    assert_eq!(obs[36 + 6 + 2], 1.0, "drone 0's channel");
    assert_eq!(obs[2 * 36 + 3 * 6 + 4], 1.0, "drone 1's channel");
    // Mean and min of (-1, 0) after drone 0 leaves the grid.
    let mut p2 = fixed(&[0, 0, 4, 4], &[0, 5, 5, 0]);
    p2.simultaneous = true;
    for (how, want) in [(JointReward::Mean, -0.5), (JointReward::Min, -1.0)] {
        p2.joint_reward = how;
        let mut env = Centralized::new(p2.clone()).unwrap();
        env.reset(Some(0), &mut obs);
        let s = env.step(Action::Discrete(encode_joint_action(&[UP, STAND])), &mut obs);
        assert_eq!(s.reward, want);
    }
    p.drones = 5;
    p.fixed_starts.clear();
    let e = Centralized::new(p).unwrap_err();
    assert!(
        matches!(e, DroneError::JointActionsTooMany { actions: 3125, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("max_joint_actions = 625"), "{e}");
}

#[test]
fn the_same_seed_gives_the_same_episodes() {
    let p = DroneParams {
        drones: 2,
        targets: 3,
        ..DroneParams::default()
    };
    let run = |seed| {
        let mut env = Distributed::new(p.clone()).unwrap();
        let mut obs = vec![0.0; env.observation_space().flat_len()];
        let mut trace = Vec::new();
        for ep in 0..3 {
            env.reset(if ep == 0 { Some(seed) } else { None }, &mut obs);
            trace.push(format!(
                "{:?}{:?}",
                env.world().target_centres(),
                env.world().positions()
            ));
            for t in 0..100 {
                let s = env.step(Action::Discrete(t * 7 % 5), &mut obs);
                trace.push(format!("{}{:?}", s.reward, obs.iter().sum::<f32>()));
            }
        }
        trace
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
}

#[test]
fn random_targets_sit_in_distinct_regions() {
    let p = DroneParams {
        drones: 2,
        targets: 4,
        ..DroneParams::default()
    };
    let mut w = DroneSwarm::new(p).unwrap();
    let mut seen = std::collections::HashSet::new();
    for ep in 0..50 {
        w.reset(if ep == 0 { Some(9) } else { None });
        let mut quadrants: Vec<_> = w.target_centres().iter().map(|&(y, x)| (y / 3, x / 3)).collect();
        quadrants.sort();
        quadrants.dedup();
        assert_eq!(quadrants.len(), 4, "{:?}", w.target_centres());
        seen.insert(w.target_centres().to_vec());
        assert_ne!(w.positions()[0], w.positions()[1]);
    }
    assert!(seen.len() > 40, "placements vary between episodes");
}

#[test]
fn observation_channels_and_bad_parameters() {
    let mut w = DroneSwarm::new(fixed(&[1, 1, 4, 4], &[0, 0, 5, 5])).unwrap();
    w.reset(Some(0));
    let mut o = vec![0.0; w.obs_len()];
    w.observe(1, &mut o);
    assert_eq!(o[36 + 4 * 6 + 4], 1.0, "own cell");
    assert_eq!(o[72 + 6 + 1], 1.0, "the other drone");
    assert_eq!(o[36..].iter().sum::<f32>(), 2.0);
    let p = DroneParams {
        targets: 50,
        ..DroneParams::default()
    };
    assert!(matches!(
        DroneSwarm::new(p).unwrap_err(),
        DroneError::Invalid { field: "targets", .. }
    ));
    let p = fixed(&[1, 9], &[0, 0]);
    let e = DroneSwarm::new(p).unwrap_err();
    assert!(e.to_string().contains("drone.fixed_starts"), "{e}");
    let mut p = fixed(&[1, 1, 2, 2], &[0, 0]);
    p.simultaneous = true;
    assert_eq!(
        Distributed::new(p).unwrap_err(),
        DroneError::SimultaneousNeedsMultiAgent
    );
    let mut w = DroneSwarm::new(fixed(&[1, 1], &[0, 0])).unwrap();
    w.reset(Some(0));
    let mut r = [0.0];
    assert!(w.step(&[7], &mut r).is_err());
}

#[test]
fn shaping_pays_each_target_taken_as_a_difference_of_potentials() {
    let mut p = fixed(&[0, 1, 3, 2], &[0, 0, 3, 3]);
    p.shaping = 0.5;
    p.shaping_gamma = 0.9;
    let mut w = DroneSwarm::new(p).unwrap();
    w.reset(Some(0));
    let mut r = [0.0; 2];
    w.step(&[LEFT, STAND], &mut r).unwrap(); // drone 0 takes a target: 0.5 * (0.9 * 1 - 0)
    assert!(
        (r[0] - 0.45).abs() < 1e-12 && (r[1] - 0.45).abs() < 1e-12,
        "{r:?}"
    );
    w.step(&[STAND, RIGHT], &mut r).unwrap(); // both: success 1 + 0.5 * (0.9 * 2 - 1)
    assert!((r[0] - 1.4).abs() < 1e-12, "{r:?}");
    w.step(&[STAND, STAND], &mut r).unwrap(); // staying: 1 + 0.5 * (0.9 * 2 - 2)
    assert!((r[0] - 0.9).abs() < 1e-12, "{r:?}");
    w.step(&[STAND, LEFT], &mut r).unwrap(); // drone 1 leaves its target: 0.5 * (0.9 - 2)
    assert!((r[0] + 0.55).abs() < 1e-12, "{r:?}");
}

#[test]
fn a_shared_map_gives_every_drone_what_any_drone_saw() {
    for shared in [false, true] {
        let mut p = fixed(&[0, 0, 5, 5], &[3, 3]);
        p.shared_map = shared;
        let mut w = DroneSwarm::new(p).unwrap();
        w.reset(Some(0));
        let real = w.real_map()[5 * 6 + 5];
        assert_eq!(
            w.known_map(0)[5 * 6 + 5] == real,
            shared,
            "drone 0 sees drone 1's corner: {shared}"
        );
        assert_eq!(w.known_map(1)[0], if shared { w.real_map()[0] } else { 1.0 });
    }
}
