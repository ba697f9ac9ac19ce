//! The look-ahead baseline of the thesis (section 3.1.1, Figures 4.10–4.11): try every sequence of the
//! next `t` actions on the drone's *known* map, score it by the sum of the known values of the cells it
//! visits (an unseen cell counts 1, so unexplored ground attracts) plus the leave malus for every move off
//! the grid, and take the first action of the best sequence. The cost is 5^t sequences per decision.

use hive_common::env::drone::{DroneSwarm, NUM_ACTIONS};

/// The best first action for drone `i` over a horizon of `t ≥ 1` steps (ties: the lowest action index,
/// so Stand wins a tie).
pub fn lookahead_action(world: &DroneSwarm, i: usize, t: usize) -> usize {
    let known = world.known_map(i);
    let w = world.grid();
    let leave = world.params().leave_malus;
    let (y, x) = world.positions()[i];
    let mut best = (f64::NEG_INFINITY, 0);
    for a in 0..NUM_ACTIONS {
        let score = value_of(known, w, leave, (y, x), a, t.max(1));
        if score > best.0 {
            best = (score, a);
        }
    }
    best.1
}

/// Score of taking `a` from `pos` and then the best continuation for `depth − 1` more steps.
fn value_of(known: &[f32], w: usize, leave: f64, pos: (usize, usize), a: usize, depth: usize) -> f64 {
    let (y, x) = pos;
    let to = match a {
        0 => Some((y, x)),
        1 => x.checked_sub(1).map(|x| (y, x)),
        2 => (x + 1 < w).then_some((y, x + 1)),
        3 => (y + 1 < w).then_some((y + 1, x)),
        _ => y.checked_sub(1).map(|y| (y, x)),
    };
    let (next, penalty) = match to {
        Some(c) => (c, 0.0),
        None => (pos, leave),
    };
    let here = known[next.0 * w + next.1] as f64 + penalty;
    if depth == 1 {
        return here;
    }
    let rest = (0..NUM_ACTIONS)
        .map(|b| value_of(known, w, leave, next, b, depth - 1))
        .fold(f64::NEG_INFINITY, f64::max);
    here + rest
}

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::env::drone::DroneParams;

    #[test]
    fn it_climbs_the_known_map_and_explores_the_unknown() {
        let p = DroneParams {
            fixed_starts: vec![2, 2],
            fixed_targets: vec![2, 3],
            ..DroneParams::default()
        };
        let mut w = DroneSwarm::new(p).unwrap();
        w.reset(Some(0));
        // The target's centre (value 0.8) is right of the drone and visible: t = 1 goes right.
        assert_eq!(lookahead_action(&w, 0, 1), 2);
        let mut r = [0.0];
        w.step(&[2], &mut r).unwrap();
        assert_eq!(r[0], 1.0);
        // On the centre with everything around known and lower: stand.
        assert_eq!(lookahead_action(&w, 0, 1), 0);
        // With a 3-step horizon the unseen cells (value 1) two columns away beat 0.8 per step.
        assert_ne!(lookahead_action(&w, 0, 3), 0);
        // In a corner, no sequence leaves the grid.
        let p = DroneParams {
            fixed_starts: vec![0, 0],
            fixed_targets: vec![5, 5],
            ..DroneParams::default()
        };
        let mut w = DroneSwarm::new(p).unwrap();
        w.reset(Some(0));
        for t in 1..=4 {
            let a = lookahead_action(&w, 0, t);
            assert!(a == 2 || a == 3, "t={t}: {a}");
        }
    }
}
