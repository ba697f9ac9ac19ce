//! `[[curriculum.stage]]`: a run in stages, each a set of env keys on top of the config and an end.
//!
//! ```toml
//! [[curriculum.stage]]
//! set = { "fps.difficulty" = "easy" }
//! until_return = 500
//! over_episodes = 50
//! max_steps = 500000
//! [[curriculum.stage]]
//! set = { "fps.difficulty" = "hard" }   # the last stage runs to total_steps
//! ```
//!
//! Why an array of tables whose `set` holds dotted keys: a stage's keys are the config's own, so a
//! stage's config is the run's config with its `set` applied and checked whole, by the same code as a
//! file ([`crate::config::Config::stage`]): a wrong key or value gets the answer the key itself gets.
//! A stage's own keys (its name and end) are a section declared like every other. Only the env
//! sections can be set ([`STAGE_SECTIONS`]): the weights, the optimiser and the normalisers carry over
//! from stage to stage, so the learner's keys stay the run's.

use super::schema::{Check, ConfigError, Flat, KeyDoc, closest, flatten};
use crate::config_section;

/// The sections a stage may set keys of: the envs' parameters.
pub const STAGE_SECTIONS: &[&str] = &["fps", "double_pendulum", "drone"];

config_section! {
    /// One `[[curriculum.stage]]`: its name and when it ends (whichever comes first). The last stage runs to total_steps and takes no end.
    pub struct StageConfig in "curriculum.stage" {
        /// Shown in the progress line ("stage 2/3: medium"); empty: the values the stage sets.
        name: String = String::new(), Check::Any;
        /// End the stage once the mean return of its last over_episodes episodes reaches this (inf: never).
        until_return: f64 = f64::INFINITY, Check::Any;
        /// End the stage once the success rate of its last over_episodes episodes reaches this, in [0, 1] (inf: never); envs that define success only (the FPS levels, DotCenter, the drones).
        until_success: f64 = f64::INFINITY, Check::Any;
        /// Episodes the thresholds are measured over: the stage's own, collected with its envs (none before it has this many).
        over_episodes: usize = 100, Check::Range(1.0, 1e7);
        /// End the stage after this many env steps in it (0: no budget).
        max_steps: u64 = 0, Check::Range(0.0, 1e12);
    }
}

/// One stage: the config keys it sets and its end.
#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    /// Dotted keys of [`STAGE_SECTIONS`] (`fps.difficulty`) and their values, as written.
    pub set: Flat,
    pub end: StageConfig,
}

impl Stage {
    /// What the progress line calls it: its name, or the values it sets (`easy`; `difficulty=easy,
    /// frame_skip=2` when there are several).
    pub fn label(&self) -> String {
        if !self.end.name.is_empty() {
            return self.end.name.clone();
        }
        let text = |v: &toml::Value| v.as_str().map_or_else(|| v.to_string(), str::to_string);
        if let (1, Some(v)) = (self.set.len(), self.set.values().next()) {
            return text(v);
        }
        let field = |k: &str| k.rsplit_once('.').map_or(k, |(_, f)| f).to_string();
        let parts: Vec<String> = self
            .set
            .iter()
            .map(|(k, v)| format!("{}={}", field(k), text(v)))
            .collect();
        parts.join(", ")
    }

    /// Whether it ends before the run does: on a threshold or a step budget.
    pub fn has_end(&self) -> bool {
        let e = &self.end;
        e.until_return.is_finite() || e.until_success.is_finite() || e.max_steps > 0
    }

    /// The stage as it is written back into a run's `config.toml` (see [`take`]).
    pub fn to_value(&self) -> toml::Value {
        let mut t = self.end.to_table();
        let set: toml::Table = self.set.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        t.insert("set".into(), toml::Value::Table(set));
        toml::Value::Table(t)
    }
}

/// The stage keys `hive config keys` prints: the section's and `set`.
pub fn keys() -> Vec<KeyDoc> {
    let mut keys = vec![KeyDoc {
        name: format!("{}.set", StageConfig::SECTION),
        kind: "table",
        default: toml::Value::Table(toml::Table::new()),
        check: Check::Any,
        doc: "The config keys of the stage's envs, e.g. { \"fps.difficulty\" = \"easy\" }: keys of [fps], [double_pendulum] or [drone], checked as the keys themselves.",
    }];
    keys.extend(StageConfig::keys());
    keys
}

/// Take the curriculum out of a flattened document: its stages in order (none without one). Every
/// stage's own keys are checked here; what it sets is checked against the whole config by the caller.
/// `curriculum.stage.N.KEY` (from `--set`) sets `KEY` of stage `N` (from 1), `KEY` being one of the
/// stage's own or `set.SECTION.FIELD`.
pub fn take(flat: &mut Flat) -> Result<Vec<Stage>, ConfigError> {
    let mut items = match flat.remove("curriculum.stage") {
        None => Vec::new(),
        Some(toml::Value::Array(items)) => items,
        Some(raw) => {
            return Err(ConfigError::WrongType {
                key: "curriculum.stage".into(),
                value: raw.to_string(),
                expected: "a list of tables, each written as [[curriculum.stage]]".into(),
            });
        }
    };
    let ours: Vec<String> = flat
        .keys()
        .filter(|k| *k == "curriculum" || k.starts_with("curriculum."))
        .cloned()
        .collect();
    let stages = items.len();
    for key in ours {
        let value = flat.remove(&key).unwrap_or(toml::Value::Boolean(false));
        let mis = || ConfigError::Invalid {
            key: key.clone(),
            message: format!(
                "the curriculum is a list of stages, each written as [[curriculum.stage]]; `--set curriculum.stage.N.KEY=VALUE` sets KEY of stage N (1 to {stages})"
            ),
        };
        let rest = key.strip_prefix("curriculum.stage.").ok_or_else(mis)?;
        let (n, field) = rest.split_once('.').ok_or_else(mis)?;
        let n: usize = n.parse().map_err(|_| mis())?;
        let item = n
            .checked_sub(1)
            .and_then(|i| items.get_mut(i))
            .and_then(toml::Value::as_table_mut)
            .ok_or_else(mis)?;
        match field.strip_prefix("set.") {
            Some(set_key) => {
                let set = item
                    .entry("set")
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                if let Some(t) = set.as_table_mut() {
                    // the same key written nested (`set = { fps = { ... } }`) goes too
                    flatten_in_place(t);
                    t.insert(set_key.to_string(), value);
                }
            }
            None => {
                item.insert(field.to_string(), value);
            }
        }
    }
    items
        .iter()
        .enumerate()
        .map(|(i, item)| stage(item).map_err(|e| e.in_stage(i + 1)))
        .collect()
}

/// A table of config keys with each nested table flattened into dotted keys.
fn flatten_in_place(t: &mut toml::Table) {
    let mut flat = Flat::new();
    flatten("", t, &mut flat);
    *t = flat.into_iter().collect();
}

/// One stage's table: `set` flattened, the other keys read as [`StageConfig`].
fn stage(item: &toml::Value) -> Result<Stage, ConfigError> {
    let wrong = |key: &str, v: &toml::Value, expected: &str| ConfigError::WrongType {
        key: key.into(),
        value: v.to_string(),
        expected: expected.into(),
    };
    let table = item
        .as_table()
        .ok_or_else(|| wrong("curriculum.stage", item, "a table"))?;
    let (mut own, mut set) = (Flat::new(), Flat::new());
    for (k, v) in table {
        if k == "set" {
            let t = v.as_table().ok_or_else(|| {
                wrong(
                    "curriculum.stage.set",
                    v,
                    "a table of config keys, e.g. { \"fps.difficulty\" = \"easy\" }",
                )
            })?;
            flatten("", t, &mut set);
        } else {
            own.insert(format!("{}.{k}", StageConfig::SECTION), v.clone());
        }
    }
    let known = keys();
    if let Some(key) = own.keys().find(|k| !known.iter().any(|d| &d.name == *k)) {
        return Err(ConfigError::UnknownKey {
            key: key.clone(),
            closest: closest(key, known.iter().map(|d| d.name.as_str())),
            section_keys: known.iter().map(|d| d.name.clone()).collect(),
        });
    }
    let end = StageConfig::from_flat(&own)?;
    let s = end.until_success;
    if !(s == f64::INFINITY || (0.0..=1.0).contains(&s)) {
        return Err(ConfigError::OutOfRange {
            key: "curriculum.stage.until_success".into(),
            value: s.to_string(),
            allowed: "a float in [0, 1], or inf (never)".into(),
        });
    }
    if let Some(key) = set.keys().find(|k| {
        !STAGE_SECTIONS
            .iter()
            .any(|s| k.split_once('.').is_some_and(|(section, _)| section == *s))
    }) {
        // A key no section knows gets the file's answer (the closest known key) from the caller.
        if super::all_keys().iter().any(|d| &d.name == key) {
            return Err(ConfigError::Invalid {
                key: format!("curriculum.stage.set.{key}"),
                message: format!(
                    "a stage sets env keys only ([{}]); the run's other keys carry over from stage to stage",
                    STAGE_SECTIONS.join("], [")
                ),
            });
        }
    }
    if set.is_empty() {
        return Err(ConfigError::Invalid {
            key: "curriculum.stage.set".into(),
            message: "a stage sets at least one env key, e.g. set = { \"fps.difficulty\" = \"easy\" }".into(),
        });
    }
    Ok(Stage { set, end })
}

#[cfg(test)]
mod tests {
    use crate::config::from_str;
    use crate::config::schema::ConfigError;

    const TWO: &str = "env = \"CartDoublePendulum-v0\"\n\
        [[curriculum.stage]]\nset = { \"double_pendulum.task\" = \"balance\" }\nmax_steps = 1000\n\
        [[curriculum.stage]]\nset = { double_pendulum = { task = \"swing_up\", alive_bonus = 2.0 } }\nname = \"up\"\n";

    #[test]
    fn stages_parse_round_trip_and_make_their_configs() {
        let c = from_str(TWO, "c.toml", &[]).unwrap();
        assert_eq!(c.curriculum.len(), 2);
        assert_eq!(c.curriculum[0].end.max_steps, 1000);
        assert_eq!(c.curriculum[0].end.until_return, f64::INFINITY);
        assert_eq!(
            (c.curriculum[0].label(), c.curriculum[1].label()),
            ("balance".into(), "up".into())
        );
        // A stage's config is the run's with its keys set; the run's own stays as written.
        use crate::env::cart_double_pendulum::Task;
        assert_eq!(c.stage_env_params(0).double_pendulum.task, Task::Balance);
        let up = c.stage_env_params(1).double_pendulum;
        assert_eq!((up.task, up.alive_bonus), (Task::SwingUp, 2.0));
        assert_eq!(c.final_env_params().double_pendulum.task, Task::SwingUp);
        assert_eq!(c.double_pendulum.task, "balance");
        // The resolved config.toml (what actor processes and `hive eval` read) keeps the curriculum.
        let again = from_str(&c.to_toml(), "x.toml", &[]).unwrap();
        assert_eq!(again, c);
        // Without a curriculum a stage is the config itself.
        let plain = from_str("", "p.toml", &[]).unwrap();
        assert_eq!(plain.stage(3), plain);
    }

    #[test]
    fn set_reaches_a_stage_by_its_number() {
        let sets = [
            "curriculum.stage.1.max_steps=64".to_string(),
            "curriculum.stage.2.set.double_pendulum.episode_steps=7".to_string(),
        ];
        let c = from_str(TWO, "c.toml", &sets).unwrap();
        assert_eq!(c.curriculum[0].end.max_steps, 64);
        assert_eq!(c.stage_env_params(1).double_pendulum.episode_steps, 7);
        assert_eq!(
            c.stage_env_params(1).double_pendulum.alive_bonus,
            2.0,
            "the rest stays"
        );
        let e = from_str(TWO, "c.toml", &["curriculum.stage.3.max_steps=1".into()]).unwrap_err();
        assert!(e.to_string().contains("1 to 2"), "{e}");
    }

    fn refused(doc: &str) -> String {
        from_str(
            &format!("env = \"Fps-DeadlyCorridor-v0\"\nppo.network = \"nature_cnn\"\n{doc}"),
            "c.toml",
            &[],
        )
        .unwrap_err()
        .to_string()
    }

    #[test]
    fn a_bad_stage_is_refused_naming_the_stage_and_the_key() {
        let stages = |first: &str| {
            format!(
                "[[curriculum.stage]]\n{first}\nmax_steps = 10\n[[curriculum.stage]]\nset = {{ \"fps.difficulty\" = \"hard\" }}\n"
            )
        };
        // A wrong value gets the key's own answer: its allowed values.
        let e = refused(&stages("set = { \"fps.difficulty\" = \"extreme\" }"));
        assert!(e.starts_with("curriculum stage 1:"), "{e}");
        assert!(
            e.contains("fps.difficulty") && e.contains("easy, medium, hard"),
            "{e}"
        );
        // A misspelt key, the closest one.
        let e = refused(&stages("set = { \"fps.dificulty\" = \"easy\" }"));
        assert!(e.contains("did you mean `fps.difficulty`"), "{e}");
        // A learner key: the weights and optimiser carry over.
        let e = refused(&stages("set = { \"ppo.learning_rate\" = 0.1 }"));
        assert!(
            e.contains("curriculum.stage.set.ppo.learning_rate") && e.contains("env keys only"),
            "{e}"
        );
        // A stage's own keys are checked too.
        let e = refused(&stages(
            "set = { \"fps.difficulty\" = \"easy\" }\nuntil_retrun = 5",
        ));
        assert!(e.contains("did you mean `curriculum.stage.until_return`"), "{e}");
        let e = refused(&stages(
            "set = { \"fps.difficulty\" = \"easy\" }\nuntil_success = 2",
        ));
        assert!(
            e.contains("curriculum.stage.until_success") && e.contains("[0, 1]"),
            "{e}"
        );
        // Every stage but the last ends; the last runs to total_steps.
        let e = refused(
            "[[curriculum.stage]]\nset = { \"fps.difficulty\" = \"easy\" }\n[[curriculum.stage]]\nset = { \"fps.difficulty\" = \"hard\" }\n",
        );
        assert!(e.contains("stage 1") && e.contains("needs an end"), "{e}");
        let e = refused("[[curriculum.stage]]\nset = { \"fps.difficulty\" = \"easy\" }\nmax_steps = 5\n");
        assert!(e.contains("last stage runs to total_steps"), "{e}");
        // Written as one table instead of a list.
        let e = refused("[curriculum.stage]\nmax_steps = 5\n");
        assert!(e.contains("[[curriculum.stage]]"), "{e}");
    }

    #[test]
    fn a_stage_keeps_the_network_and_runs_with_ppo() {
        // The drone's view grows with the grid: another observation, another network.
        let e = from_str(
            "env = \"Drone-v0\"\n[[curriculum.stage]]\nset = { \"drone.grid\" = 8 }\nmax_steps = 5\n[[curriculum.stage]]\nset = { \"drone.grid\" = 6 }\n",
            "c.toml",
            &[],
        )
        .unwrap_err();
        assert!(matches!(e, ConfigError::InStage { stage: 1, .. }), "{e}");
        assert!(e.to_string().contains("keeps the network"), "{e}");
        let e = from_str(&format!("algo = \"dqn\"\n{TWO}"), "c.toml", &[]).unwrap_err();
        assert!(e.to_string().contains("algo = \"ppo\""), "{e}");
    }
}
