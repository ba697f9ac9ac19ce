//! `hive play`'s loop on a scripted screen (no window): the keys become the level's actions, the
//! recording of what was played replays exactly, and an episode the window closed on is left out.

use hive_common::config;
use hive_deploy::play::{Keys, Screen, play};
use hive_deploy::recording::{self, ActionRecorder, make_env};

/// Holds the keys of `script` in turn, one per frame shown, then closes (after `frames` frames).
struct Scripted {
    script: Vec<Keys>,
    shown: usize,
    frames: usize,
}

impl Screen for Scripted {
    fn show(&mut self, rgb: &[u8], title: &str) -> Result<Option<Keys>, String> {
        assert_eq!(rgb.len(), 320 * 200 * 3);
        assert!(title.contains("hive play Fps-"), "{title}");
        self.shown += 1;
        Ok((self.shown <= self.frames).then(|| self.script[self.shown % self.script.len()]))
    }
}

fn keys(s: &str) -> Keys {
    Keys {
        left: s == "left",
        right: s == "right",
        space: s == "space",
        up: s == "up",
        ..Keys::default()
    }
}

#[test]
fn played_episodes_replay_exactly_and_an_unfinished_one_is_left_out() {
    let dir = std::env::temp_dir().join(format!("hive-play-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (id, sets) in [
        ("Fps-Basic-v0", vec!["fps.frame_skip=4".to_string()]),
        (
            "Fps-DeadlyCorridor-v0",
            vec!["fps.difficulty=easy".into(), "fps.frame_skip=4".into()],
        ),
    ] {
        let cfg = config::from_str("", "--set", &sets).unwrap();
        // No key on some frames: the level waits, and those frames are no steps.
        let script = ["right", "", "space", "up", "left", "left", "space", ""]
            .map(keys)
            .to_vec();
        let mut screen = Scripted {
            script,
            shown: 0,
            frames: 100_000,
        };
        let mut rec = ActionRecorder::new(id, &cfg, 9);
        let result = play(make_env(id, &cfg).unwrap(), 9, 2, &mut screen, &mut |s| {
            rec.observe(s)
        })
        .unwrap();
        assert_eq!(result.returns.len(), 2, "{id}");
        let steps: usize = result.lengths.iter().sum();
        assert!(screen.shown > steps, "{id}: frames without a key are no steps");
        let path = dir.join("played.json");
        rec.write(&path).unwrap();
        let read = recording::read(&path).unwrap();
        let replayed = recording::replay(&read, &path, &mut |_| {}).unwrap();
        assert_eq!(replayed, result, "{id}");

        // The window closes during the second episode: only the first is recorded. Every frame of
        // this script holds a key (one step each), so the full run's lengths say when to close.
        let close_script = ["space", "right"].map(keys).to_vec();
        let run = |frames: usize| {
            let mut screen = Scripted {
                script: close_script.clone(),
                shown: 0,
                frames,
            };
            let mut rec = ActionRecorder::new(id, &cfg, 9);
            let result = play(make_env(id, &cfg).unwrap(), 9, 2, &mut screen, &mut |s| {
                rec.observe(s)
            })
            .unwrap();
            (result, rec)
        };
        let (full, _) = run(100_000);
        assert!(full.lengths[1] >= 2, "{id}: {full:?}");
        let (result, mut rec) = run(full.lengths[0] + full.lengths[1] / 2);
        assert_eq!(result.returns, full.returns[..1], "{id}");
        rec.drop_unfinished();
        assert_eq!(rec.recording().episodes.len(), 1);
        rec.write(&path).unwrap();
        let replayed = recording::replay(&recording::read(&path).unwrap(), &path, &mut |_| {}).unwrap();
        assert_eq!(replayed, result);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
