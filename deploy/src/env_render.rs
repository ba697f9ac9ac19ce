//! `hive env render ID --seed S --out frame.png`: what a person sees of an FPS level (320x200 RGB, the
//! seed's projection plane) after `reset(seed)` and, optionally, some steps of the level's scripted
//! policy. The PNG goes through the `png` crate `hive eval --render` already uses.

use std::path::Path;

use hive_common::config;
use hive_common::env::fps::render::View;
use hive_common::env::registry;

use crate::render::{Frame, write_png};

/// Reset `id` with `seed`, play `steps` scripted steps (fewer if the episode ends), write the person's
/// view to `out`. `sets` are config overrides (`fps.difficulty=easy`).
pub fn render(id: &str, seed: u64, steps: usize, sets: &[String], out: &Path) -> Result<(), String> {
    let cfg = config::from_str("", "--set", sets).map_err(|e| e.to_string())?;
    let mut env = registry::make(id, &cfg.env_params()).map_err(|e| e.to_string())?;
    let game = env.as_game_mut().ok_or_else(|| {
        format!(
            "`hive env render` draws the FPS levels ({}), not `{id}`; `hive eval --render` draws the others",
            registry::game_ids().join(", ")
        )
    })?;
    let mut obs = vec![0u8; game.observation_space().flat_len()];
    game.reset_u8(Some(seed), &mut obs);
    for _ in 0..steps {
        let a = game.scripted_action();
        let s = game.step_u8(hive_common::env::Action::Discrete(a), &mut obs);
        if s.terminated || s.truncated {
            break;
        }
    }
    let (width, height) = View::PERSON;
    let mut rgb = vec![0u8; width * height * 3];
    game.person_view(&mut rgb);
    write_png(
        out,
        &Frame {
            width: width as u32,
            height: height as u32,
            rgb,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_renders_to_a_png_and_another_env_is_refused() {
        let dir = std::env::temp_dir().join(format!("hive-env-render-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("frame.png");
        render(
            "Fps-DeadlyCorridor-v0",
            1,
            20,
            &["fps.difficulty=easy".into()],
            &out,
        )
        .unwrap();
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let e = render("CartPole-v1", 1, 0, &[], &out).unwrap_err();
        assert!(e.contains("Fps-Basic-v0"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
