//! `hive play ID`: a person plays an FPS level in a window, the level as the agent plays it: the
//! same env, config keys (`--set`) and actions, one action per step (with the frame skip's tics).
//! The window shows the person's view (320x200 RGB, scaled); the arrows and space are the level's
//! actions (`move_left`/`turn_left` ←, `move_right`/`turn_right` →, `forward` ↑, `backward` ↓,
//! `shoot` space), Escape or closing the window ends it. While a key is held the level steps at
//! `--steps-per-s`; with no key held it waits, as the env waits for the agent's next action (the
//! levels have no "do nothing" action). `--record FILE` writes the finished episodes for `hive eval
//! --replay FILE` ([`crate::recording`]).
//!
//! The window is minifb's X11 backend: it loads libX11 and libXcursor with `dlopen` when the window
//! opens, so building needs no X libraries (a CI machine without them builds and tests as before)
//! and running without a display is an error that says so. Wayland is left out (its crates link
//! system libraries); minifb's X11 window runs under XWayland and Xvfb alike
//! (`scripts/play_under_xvfb.sh`). The loop is written over [`Screen`], so a test plays it with
//! scripted keys and no window.

use std::path::PathBuf;

use hive_common::config;
use hive_common::env::fps::render::View;
use hive_common::env::{Action, Env, registry};
use hive_common::eval::{EvalResult, EvalStep};

use crate::eval_policy::Counters;
use crate::recording::{ActionRecorder, make_env};

/// Play an FPS level in a window.
#[derive(clap::Args, Debug, Clone)]
#[command(after_help = "Examples:
  hive play Fps-Basic-v0
  hive play Fps-DeadlyCorridor-v0 --set fps.difficulty=easy --record corridor.json
  hive eval --replay corridor.json --render frames/   # frames/episode-1.gif")]
pub struct PlayArgs {
    /// The level (`hive env list`; the FPS levels).
    pub id: String,
    /// Write the finished episodes' actions to FILE, for `hive eval --replay FILE`.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Config overrides for the level, e.g. `--set fps.difficulty=easy` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Seed of the first episode [default: the default config's seed + 100000, as `hive eval`].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Episodes to play; closing the window ends earlier.
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Window pixels per pixel of the 320x200 view (1, 2, 4 or 8).
    #[arg(long, default_value_t = 2)]
    pub scale: usize,
    /// Steps per second while a key is held (each step is `fps.frame_skip` tics).
    #[arg(long, default_value_t = 12)]
    pub steps_per_s: usize,
}

/// The keys held now.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Keys {
    pub up: bool,
    pub down: bool,
    pub left: bool,
    pub right: bool,
    pub space: bool,
    /// Escape: stop playing.
    pub quit: bool,
}

/// What shows the level and reads the keyboard: the window, or a test's script.
pub trait Screen {
    /// Show `rgb` (the 320x200 person's view) titled `title` until the next step is due; the keys
    /// held then, or `None` when the window was closed.
    fn show(&mut self, rgb: &[u8], title: &str) -> Result<Option<Keys>, String>;
}

/// The action `keys` ask for on a level whose actions are `names` (shooting first when several are
/// held); `None` when none of the level's keys is held.
pub fn action_for(names: &[&str], keys: Keys) -> Option<usize> {
    let held = |name: &str| match name {
        "shoot" => keys.space,
        "move_left" | "turn_left" => keys.left,
        "move_right" | "turn_right" => keys.right,
        "forward" => keys.up,
        "backward" => keys.down,
        _ => false,
    };
    let shoot = names.iter().position(|&n| n == "shoot").filter(|_| keys.space);
    shoot.or_else(|| names.iter().position(|&n| held(n)))
}

/// Play up to `episodes` episodes of `env` (the first reset seeded with `seed`) on `screen`, every
/// reset and step shown to `observer` as evaluation shows them. Ends early when the screen closes
/// or Escape is held; the result has the episodes that finished.
pub fn play(
    mut env: Box<dyn Env>,
    seed: u64,
    episodes: usize,
    screen: &mut dyn Screen,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> Result<EvalResult, String> {
    let names = env
        .as_game()
        .map(|g| g.action_names())
        .ok_or_else(|| not_a_level(env.id()))?;
    let (w, h) = View::PERSON;
    let mut rgb = vec![0u8; w * h * 3];
    let mut obs = vec![0.0f32; env.observation_space().flat_len()];
    let mut result = EvalResult {
        returns: Vec::new(),
        lengths: Vec::new(),
    };
    for ep in 0..episodes {
        env.reset((ep == 0).then_some(seed), &mut obs);
        observer(&EvalStep {
            env: &*env,
            episode: ep,
            step: 0,
            obs: &obs,
            action: None,
            reward: 0.0,
            episode_return: 0.0,
            done: false,
        });
        let (mut ret, mut len) = (0.0, 0);
        loop {
            if let Some(g) = env.as_game_mut() {
                g.person_view(&mut rgb);
            }
            let title = format!(
                "hive play {}   episode {}   step {len}   return {ret:.0}   (arrows, space; Esc quits)",
                env.id(),
                ep + 1
            );
            let keys = match screen.show(&rgb, &title)? {
                Some(k) if !k.quit => k,
                _ => return Ok(result),
            };
            let Some(a) = action_for(names, keys) else {
                continue;
            };
            let step = env.step(Action::Discrete(a), &mut obs);
            ret += step.reward;
            len += 1;
            let done = step.terminated || step.truncated;
            observer(&EvalStep {
                env: &*env,
                episode: ep,
                step: len,
                obs: &obs,
                action: Some(Action::Discrete(a)),
                reward: step.reward,
                episode_return: ret,
                done,
            });
            if done {
                break;
            }
        }
        result.returns.push(ret);
        result.lengths.push(len);
    }
    Ok(result)
}

fn not_a_level(id: &str) -> String {
    format!(
        "`hive play` plays the FPS levels ({}), not `{id}`",
        registry::game_ids().join(", ")
    )
}

/// Run `hive play`; returns the JSON line it printed (the episodes played, and the recording).
pub fn run(args: &PlayArgs) -> Result<serde_json::Value, String> {
    let cfg = config::from_str("", "--set", &args.sets).map_err(|e| e.to_string())?;
    let env = make_env(&args.id, &cfg)?;
    if env.as_game().is_none() {
        return Err(not_a_level(&args.id));
    }
    let seed = args.seed.unwrap_or(cfg.run.seed + 100_000);
    let mut screen = Window::open(&args.id, args.scale, args.steps_per_s)?;
    let mut recorder = ActionRecorder::new(&args.id, &cfg, seed);
    let mut counters = Counters::default();
    let result = play(env, seed, args.episodes, &mut screen, &mut |s| {
        recorder.observe(s);
        counters.observe(s);
        if s.done {
            eprintln!(
                "hive play: episode {} ended: return {:.2} in {} steps",
                s.episode + 1,
                s.episode_return,
                s.step
            );
        }
    })?;
    // An episode the window closed on has no end to replay to.
    recorder.drop_unfinished();
    let record = match &args.record {
        Some(path) if !result.returns.is_empty() => {
            recorder.write(path).map_err(|e| e.to_string())?;
            Some(path.display().to_string())
        }
        Some(path) => {
            eprintln!("hive play: no episode finished; {} not written", path.display());
            None
        }
        None => None,
    };
    let mut summary = serde_json::json!({
        "env": args.id,
        "seed": seed,
        "episodes": result.returns.len(),
        "returns": result.returns,
        "lengths": result.lengths,
        "record": record,
    });
    counters.add_to(&mut summary);
    println!("{summary}");
    Ok(summary)
}

/// The minifb window.
struct Window {
    window: minifb::Window,
    pixels: Vec<u32>,
}

impl Window {
    fn open(id: &str, scale: usize, steps_per_s: usize) -> Result<Window, String> {
        let scale = match scale {
            1 => minifb::Scale::X1,
            2 => minifb::Scale::X2,
            4 => minifb::Scale::X4,
            8 => minifb::Scale::X8,
            other => return Err(format!("--scale {other}: one of 1, 2, 4, 8")),
        };
        let (w, h) = View::PERSON;
        let opts = minifb::WindowOptions {
            scale,
            ..minifb::WindowOptions::default()
        };
        let mut window = minifb::Window::new(&format!("hive play {id}"), w, h, opts).map_err(|e| {
            format!(
                "cannot open a window ({e}); `hive play` needs an X display (DISPLAY, or Xvfb) and libX11"
            )
        })?;
        window.set_target_fps(steps_per_s.max(1));
        Ok(Window {
            window,
            pixels: vec![0; w * h],
        })
    }
}

impl Screen for Window {
    fn show(&mut self, rgb: &[u8], title: &str) -> Result<Option<Keys>, String> {
        if !self.window.is_open() {
            return Ok(None);
        }
        for (p, c) in self.pixels.iter_mut().zip(rgb.chunks_exact(3)) {
            *p = u32::from(c[0]) << 16 | u32::from(c[1]) << 8 | u32::from(c[2]);
        }
        self.window.set_title(title);
        let (w, h) = View::PERSON;
        self.window
            .update_with_buffer(&self.pixels, w, h)
            .map_err(|e| format!("drawing the window: {e}"))?;
        use minifb::Key;
        let down = |k| self.window.is_key_down(k);
        Ok(self.window.is_open().then(|| Keys {
            up: down(Key::Up),
            down: down(Key::Down),
            left: down(Key::Left),
            right: down(Key::Right),
            space: down(Key::Space),
            quit: down(Key::Escape),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_arrows_and_space_are_each_levels_actions() {
        let k = |f: fn(&mut Keys)| {
            let mut keys = Keys::default();
            f(&mut keys);
            keys
        };
        let basic = ["move_left", "move_right", "shoot"];
        let corridor = ["forward", "backward", "turn_left", "turn_right", "shoot"];
        assert_eq!(action_for(&basic, k(|k| k.left = true)), Some(0));
        assert_eq!(action_for(&basic, k(|k| k.right = true)), Some(1));
        assert_eq!(
            action_for(&basic, k(|k| k.up = true)),
            None,
            "Basic has no forward"
        );
        assert_eq!(action_for(&basic, Keys::default()), None);
        assert_eq!(action_for(&corridor, k(|k| k.up = true)), Some(0));
        assert_eq!(action_for(&corridor, k(|k| k.down = true)), Some(1));
        assert_eq!(action_for(&corridor, k(|k| k.right = true)), Some(3));
        let both = k(|k| {
            k.left = true;
            k.space = true;
        });
        assert_eq!(action_for(&corridor, both), Some(4), "shooting first");
    }
}
