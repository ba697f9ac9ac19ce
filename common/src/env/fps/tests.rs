//! The levels as envs: reward events, determinism, save/load, frame skip, and the scripted policy
//! against the random one (fixed seeds: the assertions are on seeded runs, never on timing).

use super::corridor::{AMMO, ENEMY_HEALTH};
use super::world::{Enemy, FIRE_COOLDOWN, Stats};
use super::*;
use crate::env::{Action, Env, Step, VecEnv};

const OBS: usize = 160 * 100;

/// Random actions from a fixed generator (splitmix64 of the step and seed), so runs are reproducible.
fn random_action(n: usize, t: u64, seed: u64) -> usize {
    let mut z = (t ^ seed.rotate_left(32)).wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    ((z ^ (z >> 31)) % n as u64) as usize
}

/// One episode from `reset(seed)`: its return, length and counters.
fn episode<L: Level>(env: &mut Fps<L>, seed: u64, scripted: bool) -> (f64, usize, Stats) {
    let mut obs = vec![0u8; OBS];
    env.reset_u8(Some(seed), &mut obs);
    let (mut ret, mut t) = (0.0, 0);
    loop {
        let a = if scripted {
            env.scripted_action()
        } else {
            random_action(L::ACTIONS.len(), t as u64, seed)
        };
        let s = env.step_u8(Action::Discrete(a), &mut obs);
        ret += s.reward;
        t += 1;
        if s.terminated || s.truncated {
            return (ret, t, env.stats());
        }
    }
}

fn step<L: Level>(env: &mut Fps<L>, a: usize) -> Step {
    let mut obs = vec![0u8; OBS];
    env.step_u8(Action::Discrete(a), &mut obs)
}

fn reset<L: Level>(params: &FpsParams, seed: u64) -> Fps<L> {
    let mut env = Fps::<L>::new(params);
    env.reset_u8(Some(seed), &mut vec![0u8; OBS]);
    env
}

/// Let the weapon cool down without doing anything else that matters (tics of `idle`).
fn cool<L: Level>(env: &mut Fps<L>, idle: usize) {
    for _ in 0..FIRE_COOLDOWN {
        step(env, idle);
    }
}

#[test]
fn basic_rewards_the_kill_punishes_a_miss_and_every_tic_and_ends_at_300_tics() {
    let p = FpsParams::default();
    let mut env = reset::<Basic>(&p, 3);
    assert_eq!(env.max_episode_steps(), Some(300));
    let plain = step(&mut env, 0);
    assert_eq!(
        (plain.reward, plain.terminated, plain.truncated),
        (-1.0, false, false)
    );
    // Shoot beside the enemy: a miss.
    env.world.enemies[0].x = env.world.player.x + 100.0;
    env.world.enemies[0].vx = 0.0;
    assert_eq!(step(&mut env, 2).reward, -6.0);
    assert_eq!(env.stats().shots, 1);
    // Pressing shoot while the weapon cools down does nothing.
    assert_eq!(step(&mut env, 2).reward, -1.0);
    assert_eq!(env.stats().shots, 1);
    cool(&mut env, 0);
    env.world.enemies[0].x = env.world.player.x;
    let kill = step(&mut env, 2);
    assert_eq!((kill.reward, kill.terminated), (99.0, true));
    assert_eq!(env.success(), Some(true));
    // Nothing but moving: truncated at the time limit.
    let mut env = reset::<Basic>(&p, 3);
    let last = (0..300).map(|t| step(&mut env, t % 2)).last().unwrap();
    assert!(last.truncated && !last.terminated);
    assert_eq!(env.success(), Some(false));
}

#[test]
fn defend_counts_kills_contacts_death_and_ammo() {
    let mut env = reset::<DefendTheCenter>(&FpsParams::default(), 5);
    let (px, py) = (env.world.player.x, env.world.player.y);
    env.world.player.angle = 0.0;
    // An enemy straight ahead: the kill is +1 and it goes back to its corner.
    env.world.enemies[1].x = px + 150.0;
    env.world.enemies[1].y = py;
    let s = step(&mut env, 2);
    assert_eq!((s.reward, s.terminated), (1.0, false));
    // Back in its corner, and already one step on its way (the enemies walk after the shot).
    let e = env.world.enemies[1];
    assert!(
        (e.x - e.home.0).hypot(e.y - e.home.1) <= defend::ENEMY_SPEED + 1e-3,
        "{e:?}"
    );
    // Contacts: 25 health each; the fourth kills, -1.
    let mut rewards = Vec::new();
    for _ in 0..4 {
        env.world.enemies[0].x = px - defend::CONTACT;
        env.world.enemies[0].y = py;
        rewards.push(step(&mut env, 0));
    }
    assert_eq!(env.world.player.health, 0);
    assert!(rewards[..3].iter().all(|s| s.reward == 0.0 && !s.terminated));
    assert_eq!((rewards[3].reward, rewards[3].terminated), (-1.0, true));
    assert_eq!(env.stats().damage_taken, 100);
    // 50 bullets, then nothing.
    let mut env = reset::<DefendTheCenter>(&FpsParams::default(), 5);
    for _ in 0..defend::AMMO as usize * (FIRE_COOLDOWN as usize + 1) {
        step(&mut env, 2);
    }
    assert_eq!((env.world.player.ammo, env.stats().shots), (0, defend::AMMO));
}

#[test]
fn the_corridor_pays_each_event_with_its_coefficient() {
    let p = FpsParams {
        difficulty: Difficulty::Easy,
        ..FpsParams::default()
    };
    let r = p.corridor;
    let mut env = reset::<DeadlyCorridor>(&p, 1);
    assert_eq!(env.world.enemies.len(), 2);
    for e in &mut env.world.enemies {
        e.timer = 1000; // no enemy fire in this test unless asked
    }
    // Forward: +progress per unit (6 units a tic).
    let s = step(&mut env, 0);
    assert_eq!(s.reward, r.progress * world::MOVE_SPEED as f64);
    // Backward: the same, negative.
    assert_eq!(step(&mut env, 1).reward, -r.progress * world::MOVE_SPEED as f64);
    // A hit that does not kill: +hit - ammo; a miss: -ammo.
    let (px, py) = (env.world.player.x, env.world.player.y);
    env.world.enemies[0].x = px + 200.0;
    env.world.enemies[0].y = py;
    assert_eq!(step(&mut env, 4).reward, r.hit - r.ammo);
    assert_eq!(env.world.enemies[0].health, ENEMY_HEALTH - 1);
    cool(&mut env, 2);
    env.world.player.angle = std::f32::consts::PI;
    assert_eq!(step(&mut env, 4).reward, -r.ammo);
    // The last bullet with enemies left: the sparse -500 as well, once.
    cool(&mut env, 2);
    env.world.player.ammo = 1;
    assert_eq!(step(&mut env, 4).reward, r.out_of_ammo - r.ammo);
    assert_eq!(env.stats().shots, 3);
    cool(&mut env, 2);
    assert_eq!(step(&mut env, 4).reward, 0.0, "no bullet, nothing happens");
    // Damage: an enemy next to the player fires every tic it is allowed; -damage per health point,
    // and the last hit is the death.
    env.world.player.health = corridor::DAMAGE;
    env.world.enemies[1].x = px + 64.0;
    env.world.enemies[1].y = py;
    let died = (0..2000).find_map(|_| {
        env.world.enemies[1].timer = 1;
        let s = step(&mut env, 2);
        (s.reward != 0.0).then_some(s)
    });
    let died = died.expect("a shot at 64 units hits within 2000 tries");
    assert_eq!(died.reward, r.death - r.damage * corridor::DAMAGE as f64);
    assert!(died.terminated);
    // The flag: +flag, terminated, a success.
    let mut env = reset::<DeadlyCorridor>(&p, 1);
    let (fx, fy) = env.world.flag.unwrap();
    env.world.player.x = fx - corridor::FLAG_REACH - 1.0;
    env.world.player.y = fy;
    let s = step(&mut env, 0);
    assert!(s.terminated);
    assert_eq!(s.reward, r.flag + r.progress * world::MOVE_SPEED as f64);
    assert_eq!(env.success(), Some(true));
    assert_eq!(AMMO, env.world.player.ammo);
}

#[test]
fn the_difficulties_have_two_four_and_six_enemies_on_longer_maps() {
    let mut widths = Vec::new();
    for (d, n) in [
        (Difficulty::Easy, 2),
        (Difficulty::Medium, 4),
        (Difficulty::Hard, 6),
    ] {
        let env = reset::<DeadlyCorridor>(
            &FpsParams {
                difficulty: d,
                ..FpsParams::default()
            },
            0,
        );
        assert_eq!(env.world.enemies.len(), n, "{d:?}");
        widths.push(env.world.map.width());
    }
    assert!(widths.windows(2).all(|w| w[0] < w[1]), "{widths:?}");
}

/// The same seed and actions give the same frames, rewards and flags; another seed another episode.
#[test]
fn every_level_is_decided_by_its_seed() {
    fn run<L: Level>(seed: u64) -> (Vec<u8>, Vec<f64>) {
        let mut env = Fps::<L>::new(&FpsParams::default());
        let mut obs = vec![0u8; OBS];
        env.reset_u8(Some(seed), &mut obs);
        let mut frames = obs.clone();
        let mut rewards = Vec::new();
        for t in 0..400 {
            let s = env.step_u8(Action::Discrete(random_action(L::ACTIONS.len(), t, 9)), &mut obs);
            rewards.push(s.reward);
            if s.terminated || s.truncated {
                env.reset_u8(None, &mut obs);
            }
            if t % 50 == 0 {
                frames.extend_from_slice(&obs);
            }
        }
        (frames, rewards)
    }
    fn check<L: Level>() {
        assert!(run::<L>(4) == run::<L>(4), "{}", L::ID);
        assert!(run::<L>(4).0 != run::<L>(5).0, "{}", L::ID);
    }
    check::<Basic>();
    check::<DefendTheCenter>();
    check::<DeadlyCorridor>();
}

/// Through the vector of envs (as actors step them): a loaded state continues every env exactly, and
/// its length never changes (actors reserve it in every rollout).
#[test]
fn a_loaded_state_continues_exactly() {
    let ids = crate::env::registry::game_ids();
    assert_eq!(ids, [Basic::ID, DefendTheCenter::ID, DeadlyCorridor::ID]);
    for id in ids {
        let mut a = VecEnv::new(id, 2, 11).unwrap();
        let n = match a.action_space() {
            crate::env::Space::Discrete(n) => *n,
            other => panic!("{other}"),
        };
        let mut len = None;
        let actions = |t: u64| [random_action(n, t, 1), random_action(n, t, 2)];
        for t in 0..500 {
            a.step_discrete(&actions(t)).unwrap();
            let mut s = Vec::new();
            a.save_state(&mut s);
            assert_eq!(*len.get_or_insert(s.len()), s.len(), "{id} at {t}");
        }
        let mut saved = Vec::new();
        a.save_state(&mut saved);
        let mut b = VecEnv::new(id, 2, 999).unwrap();
        b.step_discrete(&actions(3)).unwrap();
        b.load_state(&saved).unwrap();
        for t in 500..900 {
            a.step_discrete(&actions(t)).unwrap();
            b.step_discrete(&actions(t)).unwrap();
            assert!(a.obs_of::<u8>() == b.obs_of::<u8>(), "{id} at {t}");
            assert_eq!(a.rewards(), b.rewards(), "{id} at {t}");
            assert_eq!(a.terminated(), b.terminated(), "{id} at {t}");
        }
    }
    // Another level's state is refused.
    let mut basic = Fps::<Basic>::new(&FpsParams::default());
    let mut other = Vec::new();
    Fps::<DeadlyCorridor>::new(&FpsParams::default()).save_state(&mut other);
    assert!(basic.load_state(&other).is_err());
}

/// With `fps.frame_stack = K` the observation is (100, 160, K), channel k of pixel p the frame of
/// K - 1 - k steps ago (the newest last), the reset's frame in every channel at first; the single
/// frames are those of the same episode without a stack, and the u8 and f32 methods agree.
#[test]
fn a_frame_stack_is_the_last_k_single_frames() {
    const K: usize = 4;
    let stacked_params = FpsParams {
        frame_stack: K as u32,
        frame_skip: 2,
        ..FpsParams::default()
    };
    let single_params = FpsParams {
        frame_skip: 2,
        ..FpsParams::default()
    };
    let mut stacked = Fps::<DeadlyCorridor>::new(&stacked_params);
    let mut single = Fps::<DeadlyCorridor>::new(&single_params);
    match stacked.observation_space() {
        crate::env::Space::Box { shape, low, .. } => {
            assert_eq!((shape, low.len()), (vec![100, 160, K], OBS * K))
        }
        other => panic!("{other}"),
    }
    let mut obs = vec![0u8; OBS * K];
    let mut one = vec![0u8; OBS];
    let mut f32_obs = vec![0f32; OBS * K];
    stacked.reset_u8(Some(3), &mut obs);
    single.reset_u8(Some(3), &mut one);
    let mut history = vec![one.clone(); K];
    for t in 0..60 {
        for (p, px) in obs.chunks_exact(K).enumerate() {
            for (k, &v) in px.iter().enumerate() {
                assert_eq!(
                    v,
                    history[history.len() - K + k][p],
                    "step {t} pixel {p} channel {k}"
                );
            }
        }
        let a = random_action(5, t, 8);
        let s = stacked.step_u8(Action::Discrete(a), &mut obs);
        assert_eq!(s, single.step_u8(Action::Discrete(a), &mut one), "step {t}");
        history.push(one.clone());
    }
    assert!(
        history[K..].iter().any(|f| *f != history[0]),
        "a weak check: the view never changed"
    );
    // The f32 methods: the same stack, scaled.
    let mut again = Fps::<DeadlyCorridor>::new(&stacked_params);
    again.reset(Some(3), &mut f32_obs);
    stacked.reset_u8(Some(3), &mut obs);
    for t in 0..5 {
        let a = random_action(5, t, 8);
        again.step(Action::Discrete(a), &mut f32_obs);
        stacked.step_u8(Action::Discrete(a), &mut obs);
    }
    assert!(obs.iter().zip(&f32_obs).all(|(&u, &f)| f == u as f32 / 255.0));
}

/// A saved state carries the frame stack: a fresh env that loads it gives the same observations from
/// there on (the older frames cannot be drawn again from the world); a state without the stack, or
/// with another, is refused and leaves the env as it was.
#[test]
fn a_state_with_a_frame_stack_continues_exactly() {
    let params = FpsParams {
        frame_stack: 3,
        ..FpsParams::default()
    };
    let mut a = Fps::<DefendTheCenter>::new(&params);
    let mut obs_a = vec![0u8; OBS * 3];
    a.reset_u8(Some(5), &mut obs_a);
    for t in 0..40 {
        a.step_u8(Action::Discrete(random_action(3, t, 4)), &mut obs_a);
    }
    let mut saved = Vec::new();
    a.save_state(&mut saved);
    let mut b = Fps::<DefendTheCenter>::new(&params);
    b.load_state(&saved).unwrap();
    let mut obs_b = vec![0u8; OBS * 3];
    for t in 40..100 {
        let act = Action::Discrete(random_action(3, t, 4));
        assert_eq!(a.step_u8(act, &mut obs_a), b.step_u8(act, &mut obs_b), "step {t}");
        assert!(obs_a == obs_b, "step {t}");
    }
    let mut resaved = Vec::new();
    b.save_state(&mut resaved);
    for other in [
        FpsParams::default(),
        FpsParams {
            frame_stack: 2,
            ..params
        },
    ] {
        let mut s = Vec::new();
        Fps::<DefendTheCenter>::new(&other).save_state(&mut s);
        assert!(b.load_state(&s).is_err(), "{other:?}");
        let mut after = Vec::new();
        b.save_state(&mut after);
        assert_eq!(after, resaved, "a refused state changed nothing");
    }
}

#[test]
fn frame_skip_repeats_the_action_and_sums_the_rewards() {
    let one = FpsParams::default();
    let four = FpsParams {
        frame_skip: 4,
        ..FpsParams::default()
    };
    let mut a = reset::<DeadlyCorridor>(&one, 2);
    let mut b = reset::<DeadlyCorridor>(&four, 2);
    assert_eq!(b.max_episode_steps(), Some(2100 / 4));
    for k in 0..30 {
        let act = random_action(5, k, 3);
        let summed: f64 = (0..4).map(|_| step(&mut a, act).reward).sum();
        let mut fa = vec![0u8; OBS];
        let mut fb = vec![0u8; OBS];
        let sb = b.step_u8(Action::Discrete(act), &mut fb);
        a.draw(&mut fa);
        assert_eq!(sb.reward, summed, "step {k}");
        assert!(fa == fb, "step {k}: the last tic's frame");
    }
    // A time limit of its own, in tics.
    let short = FpsParams {
        time_limit: 10,
        frame_skip: 4,
        ..FpsParams::default()
    };
    let mut env = reset::<Basic>(&short, 0);
    assert_eq!(env.max_episode_steps(), Some(3));
    let flags: Vec<bool> = (0..3).map(|_| step(&mut env, 0).truncated).collect();
    assert_eq!(flags, [false, false, true]);
    assert_eq!(env.world.tic, 10);
}

#[test]
fn the_f32_observation_is_the_u8_one_scaled() {
    let mut a = Fps::<DefendTheCenter>::new(&FpsParams::default());
    let mut b = Fps::<DefendTheCenter>::new(&FpsParams::default());
    let (mut f, mut u) = (vec![0f32; OBS], vec![0u8; OBS]);
    a.reset(Some(8), &mut f);
    b.reset_u8(Some(8), &mut u);
    a.step(Action::Discrete(1), &mut f);
    b.step_u8(Action::Discrete(1), &mut u);
    assert!(f.iter().zip(&u).all(|(&f, &u)| f == u as f32 / 255.0));
    // The frame is a picture: more than a few grey levels.
    let mut seen = [false; 256];
    u.iter().for_each(|&p| seen[p as usize] = true);
    assert!(seen.iter().filter(|&&s| s).count() > 20);
}

/// The scripted policy is the bar, the random one the floor: on 5 fixed seeds the scripted mean
/// return is far above the random one on each level, and on the hard corridor it reaches the flag
/// every time while the random policy never does.
#[test]
fn the_scripted_policy_beats_the_random_one_on_every_level() {
    fn means<L: Level>(p: &FpsParams) -> (f64, f64, Vec<Stats>) {
        let mut env = Fps::<L>::new(p);
        let (mut s, mut r, mut stats) = (0.0, 0.0, Vec::new());
        for seed in 0..5 {
            let (ret, _, st) = episode(&mut env, seed, true);
            s += ret / 5.0;
            stats.push(st);
            r += episode(&mut env, seed, false).0 / 5.0;
        }
        (s, r, stats)
    }
    let p = FpsParams::default();
    let (s, r, _) = means::<Basic>(&p);
    assert!(s > 60.0 && s > r + 100.0, "Basic: scripted {s}, random {r}");
    let (s, r, stats) = means::<DefendTheCenter>(&p);
    assert!(s > 40.0 && s > r + 30.0, "Defend: scripted {s}, random {r}");
    assert!(stats.iter().all(|st| st.kills >= 45), "{stats:?}");
    for d in [Difficulty::Easy, Difficulty::Medium, Difficulty::Hard] {
        let p = FpsParams {
            difficulty: d,
            ..FpsParams::default()
        };
        let (s, r, stats) = means::<DeadlyCorridor>(&p);
        assert!(s > r + 2000.0, "{d:?}: scripted {s}, random {r}");
        assert!(stats.iter().all(|st| st.flag_reached), "{d:?}: {stats:?}");
        let mut env = Fps::<DeadlyCorridor>::new(&p);
        assert!(
            (0..5).all(|seed| !episode(&mut env, seed, false).2.flag_reached),
            "{d:?}"
        );
    }
}

#[test]
fn the_person_s_view_draws_the_same_world_in_colour() {
    let mut env = reset::<DeadlyCorridor>(&FpsParams::default(), 0);
    let mut rgb = vec![0u8; 320 * 200 * 3];
    env.person_view(&mut rgb);
    // The corridor's brick red is there, and the grey view is not all one colour.
    assert!(rgb.chunks(3).any(|p| p[0] > p[1] + 50 && p[0] > p[2] + 50));
    let _ = Enemy::at(0.0, 0.0, 1);
}
