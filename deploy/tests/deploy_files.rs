//! The deploy files (deploy/container, deploy/systemd, deploy/k8s) checked without a cluster: the
//! container recipe builds with the README's command, and every `hive` command line in them is one the
//! real binary takes, with the ports, volumes and `/dev/shm` sizes that binary uses. Nothing here is
//! typed twice: flags come from the binary's `--help`, `/dev/shm` from its constant and its
//! `hive config shm`, the toolchain from the workspace's `rust-version`.
//! What a real cluster adds is in docs/cluster.md ("What is checked").

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use hive_common::shm::resources::SHM_DIR;
use yaml_rust2::{Yaml, YamlLoader};

/// Flags and sub-commands that exist only in a binary built with `--features zenoh`: a binary built
/// without them cannot be asked about them, so they are reported as not checked instead.
const ZENOH_ONLY: &[&str] = &["actors", "--listen", "--connect", "--count"];

/// Where the image and the systemd hosts keep the repository's `configs/`.
const CONFIGS_INSTALLED: &str = "/opt/hive/configs/";

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(repo().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn hive(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .current_dir(repo())
        .args(args)
        .output()
        .expect("run hive")
}

/// A `hive` command line in a deploy file: its arguments after the binary, and where it is.
#[derive(Debug, Clone)]
struct HiveCommand {
    file: String,
    args: Vec<String>,
}

impl HiveCommand {
    fn sub(&self) -> &str {
        &self.args[0]
    }

    /// The value after `flag`, if given.
    fn value(&self, flag: &str) -> Option<&str> {
        let i = self.args.iter().position(|a| a == flag)?;
        self.args.get(i + 1).map(String::as_str)
    }

    /// The config file it runs, as a path in this repository.
    fn config(&self) -> Option<PathBuf> {
        let arg = self.args.get(1).filter(|a| !a.starts_with("--"))?;
        let rel = arg
            .strip_prefix(CONFIGS_INSTALLED)
            .unwrap_or_else(|| panic!("{}: config {arg} is not under {CONFIGS_INSTALLED}", self.file));
        Some(repo().join("configs").join(rel))
    }
}

// ---- the container recipe ----

/// The Containerfile's instructions, continuation lines joined, comments dropped.
fn container_instructions() -> Vec<(String, String)> {
    let text = read("deploy/container/Containerfile").replace("\\\n", " ");
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| {
            let (op, rest) = l.split_once(' ').unwrap_or((l, ""));
            (op.to_uppercase(), rest.trim().to_string())
        })
        .collect()
}

fn container_one(op: &str) -> Vec<String> {
    container_instructions()
        .into_iter()
        .filter(|(o, _)| o == op)
        .map(|(_, rest)| rest)
        .collect()
}

/// A JSON-array instruction (`ENTRYPOINT ["…"]`).
fn container_exec_form(op: &str) -> Vec<String> {
    let all = container_one(op);
    let [one] = all.as_slice() else {
        panic!("the Containerfile has {} {op} lines, expected one", all.len())
    };
    serde_json::from_str(one).unwrap_or_else(|e| panic!("{op} {one}: not a JSON array: {e}"))
}

/// The image's binary and its default command line.
fn container_command() -> (String, HiveCommand) {
    let entry = container_exec_form("ENTRYPOINT");
    let cmd = container_exec_form("CMD");
    assert_eq!(entry.len(), 1, "ENTRYPOINT is the binary alone: {entry:?}");
    (
        entry[0].clone(),
        HiveCommand {
            file: "deploy/container/Containerfile".into(),
            args: cmd,
        },
    )
}

// ---- systemd ----

/// The `KEY=VALUE` lines of a systemd unit or environment file, comments dropped.
fn key_values(rel: &str) -> Vec<(String, String)> {
    read(rel)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#') && !l.starts_with('['))
        .map(|l| {
            let (k, v) = l
                .split_once('=')
                .unwrap_or_else(|| panic!("{rel}: `{l}` is not KEY=VALUE"));
            (k.trim().to_string(), v.trim().to_string())
        })
        .collect()
}

fn unit_value(unit: &str, key: &str) -> String {
    let rel = format!("deploy/systemd/{unit}");
    let vals: Vec<String> = key_values(&rel)
        .into_iter()
        .filter(|(k, _)| k == key)
        .map(|(_, v)| v)
        .collect();
    let [one] = vals.as_slice() else {
        panic!("{rel}: {} {key}= lines, expected one", vals.len())
    };
    one.clone()
}

/// A unit's ExecStart as systemd runs it with deploy/systemd/hive.env: (binary, command line).
fn unit_command(unit: &str) -> (String, HiveCommand) {
    assert_eq!(unit_value(unit, "EnvironmentFile"), "/etc/hive/hive.env");
    let env: BTreeMap<String, String> = key_values("deploy/systemd/hive.env").into_iter().collect();
    let mut line = unit_value(unit, "ExecStart");
    for (k, v) in &env {
        line = line.replace(&format!("${{{k}}}"), v);
    }
    assert!(
        !line.contains('$'),
        "{unit}: a variable hive.env does not set: {line}"
    );
    let mut words = line.split_whitespace().map(str::to_string);
    let bin = words.next().expect("ExecStart names the binary");
    (
        bin,
        HiveCommand {
            file: format!("deploy/systemd/{unit}"),
            args: words.collect(),
        },
    )
}

// ---- Kubernetes ----

/// Every document of the files deploy/k8s/kustomization.yaml lists, with its file.
fn k8s_documents() -> Vec<(String, Yaml)> {
    let kustomization = yaml("deploy/k8s/kustomization.yaml");
    let files: Vec<String> = kustomization[0]["resources"]
        .as_vec()
        .expect("kustomization.yaml lists resources")
        .iter()
        .map(|r| r.as_str().expect("a resource is a file name").to_string())
        .collect();
    assert!(!files.is_empty());
    files
        .into_iter()
        .flat_map(|f| {
            let rel = format!("deploy/k8s/{f}");
            yaml(&rel).into_iter().map(move |d| (rel.clone(), d))
        })
        .collect()
}

fn yaml(rel: &str) -> Vec<Yaml> {
    YamlLoader::load_from_str(&read(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn k8s_one<'a>(docs: &'a [(String, Yaml)], kind: &str, name: &str) -> &'a Yaml {
    let found: Vec<&Yaml> = docs
        .iter()
        .map(|(_, d)| d)
        .filter(|d| d["kind"].as_str() == Some(kind) && d["metadata"]["name"].as_str() == Some(name))
        .collect();
    let [one] = found.as_slice() else {
        panic!("deploy/k8s: {} {kind} named {name}, expected one", found.len())
    };
    one
}

fn str_list(y: &Yaml, what: &str) -> Vec<String> {
    y.as_vec()
        .unwrap_or_else(|| panic!("{what} is a list"))
        .iter()
        .map(|a| match a {
            Yaml::String(s) => s.clone(),
            other => panic!("{what}: {other:?} is not a string (quote numbers)"),
        })
        .collect()
}

/// The pod spec of a workload and its only container.
fn pod(workload: &Yaml) -> (&Yaml, &Yaml) {
    let spec = &workload["spec"]["template"]["spec"];
    let containers = spec["containers"].as_vec().expect("containers");
    assert_eq!(containers.len(), 1, "one container a pod");
    (spec, &containers[0])
}

/// The pod's volume mounted at `path`.
fn volume_at<'a>(pod_spec: &'a Yaml, container: &Yaml, path: &str) -> &'a Yaml {
    let mount = container["volumeMounts"]
        .as_vec()
        .expect("volumeMounts")
        .iter()
        .find(|m| m["mountPath"].as_str() == Some(path))
        .unwrap_or_else(|| panic!("nothing is mounted at {path}"));
    let name = mount["name"].as_str().expect("a mount names its volume");
    pod_spec["volumes"]
        .as_vec()
        .expect("volumes")
        .iter()
        .find(|v| v["name"].as_str() == Some(name))
        .unwrap_or_else(|| panic!("no volume named {name}"))
}

/// A Kubernetes quantity (`64Mi`, `1G`, `1048576`) in bytes.
fn quantity_bytes(q: &str) -> u64 {
    let units: [(&str, u64); 8] = [
        ("Ki", 1 << 10),
        ("Mi", 1 << 20),
        ("Gi", 1 << 30),
        ("Ti", 1 << 40),
        ("k", 1_000),
        ("M", 1_000_000),
        ("G", 1_000_000_000),
        ("T", 1_000_000_000_000),
    ];
    let (digits, factor) = units
        .iter()
        .find_map(|(u, f)| q.strip_suffix(u).map(|d| (d, *f)))
        .unwrap_or((q, 1));
    digits
        .parse::<u64>()
        .unwrap_or_else(|e| panic!("quantity {q}: {e}"))
        * factor
}

/// The learner's and the actors' command lines in the manifests, with their pods.
struct K8s {
    docs: Vec<(String, Yaml)>,
}

impl K8s {
    fn load() -> Self {
        K8s {
            docs: k8s_documents(),
        }
    }

    fn learner(&self) -> &Yaml {
        k8s_one(&self.docs, "Job", "hive-learner")
    }

    fn actors(&self) -> &Yaml {
        k8s_one(&self.docs, "Deployment", "hive-actors")
    }

    fn service(&self) -> &Yaml {
        k8s_one(&self.docs, "Service", "hive-learner")
    }

    fn command(&self, workload: &Yaml, file: &str) -> HiveCommand {
        let (_, c) = pod(workload);
        assert!(
            c["command"].is_badvalue(),
            "{file}: the image's ENTRYPOINT runs hive"
        );
        HiveCommand {
            file: file.into(),
            args: str_list(&c["args"], "args"),
        }
    }
}

// ---- the binary ----

/// Whether `help` lists `flag` (`--actors <ACTORS>`, `--quiet`, `-q, --quiet`).
fn help_names(help: &str, flag: &str) -> bool {
    help.match_indices(flag).any(|(i, _)| {
        let next = help[i + flag.len()..].chars().next();
        !matches!(next, Some(c) if c.is_alphanumeric() || c == '-' || c == '_')
    })
}

/// Check `cmd` against the binary's `--help`: its sub-command exists, every flag is one the
/// sub-command takes, its config file exists and resolves. Returns what could not be checked.
fn check_against_binary(cmd: &HiveCommand) -> Vec<String> {
    let mut not_checked = Vec::new();
    let help = hive(&[cmd.sub(), "--help"]);
    if !help.status.success() {
        assert!(
            ZENOH_ONLY.contains(&cmd.sub()),
            "{}: `hive {}` is not a sub-command of the binary: {}",
            cmd.file,
            cmd.sub(),
            String::from_utf8_lossy(&help.stderr)
        );
        not_checked.push(format!("{}: hive {}", cmd.file, cmd.sub()));
        return not_checked;
    }
    let help = String::from_utf8_lossy(&help.stdout);
    for arg in cmd.args.iter().filter(|a| a.starts_with("--")) {
        let flag = arg.split('=').next().unwrap_or(arg);
        if help_names(&help, flag) {
            continue;
        }
        assert!(
            ZENOH_ONLY.contains(&flag),
            "{}: `hive {}` takes no {flag} (its --help):\n{help}",
            cmd.file,
            cmd.sub()
        );
        not_checked.push(format!("{}: hive {} {flag}", cmd.file, cmd.sub()));
    }
    if let Some(config) = cmd.config() {
        let shown = hive(&["config", "show", &config.display().to_string()]);
        assert!(
            shown.status.success(),
            "{}: {}: {}",
            cmd.file,
            config.display(),
            String::from_utf8_lossy(&shown.stderr)
        );
    }
    not_checked
}

/// `hive config shm` of a config with `actors` actor processes: the bytes `hive train` asks of /dev/shm.
fn shm_needed(config: &Path, actors: &str) -> u64 {
    let out = hive(&["config", "shm", &config.display().to_string(), "--actors", actors]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    text.trim()
        .parse()
        .unwrap_or_else(|e| panic!("hive config shm printed `{text}`: {e}"))
}

/// The port of an endpoint `tcp/HOST:PORT`, and its host.
fn endpoint(e: &str) -> (&str, u16) {
    let addr = e
        .strip_prefix("tcp/")
        .unwrap_or_else(|| panic!("endpoint {e} is not tcp/HOST:PORT"));
    let (host, port) = addr.rsplit_once(':').expect("HOST:PORT");
    (
        host,
        port.parse().unwrap_or_else(|e| panic!("port of {addr}: {e}")),
    )
}

/// Every `hive` command line in the deploy files, with the binary each names.
fn all_commands() -> Vec<(String, HiveCommand)> {
    let k8s = K8s::load();
    let image_bin = container_command().0;
    let mut all = vec![
        container_command(),
        unit_command("hive-learner.service"),
        unit_command("hive-actors.service"),
    ];
    for (w, file) in [
        (k8s.learner(), "deploy/k8s/learner.yaml"),
        (k8s.actors(), "deploy/k8s/actors.yaml"),
    ] {
        all.push((image_bin.clone(), k8s.command(w, file)));
    }
    all
}

#[test]
fn the_container_recipe_builds_with_the_readmes_command() {
    let readme = read("README.md");
    let documented: Vec<&str> = readme
        .lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| l.starts_with("cargo "))
        .collect();
    let builds: Vec<String> = container_one("RUN")
        .into_iter()
        .flat_map(|r| {
            r.split("&&")
                .map(str::trim)
                .filter(|s| s.starts_with("cargo "))
                .map(str::to_string)
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(!builds.is_empty(), "the Containerfile runs no cargo command");
    for b in &builds {
        assert!(
            documented.contains(&b.as_str()),
            "the Containerfile runs `{b}`, which the README does not document: {documented:?}"
        );
    }

    // The toolchain is the workspace's, the binary the one cargo builds.
    let workspace: toml::Table = read("Cargo.toml").parse().unwrap();
    let rust = workspace["workspace"]["package"]["rust-version"]
        .as_str()
        .unwrap();
    assert!(
        container_one("ARG").contains(&format!("RUST_VERSION={rust}")),
        "the build image's Rust is not the workspace's rust-version {rust}"
    );
    let deploy: toml::Table = read("deploy/Cargo.toml").parse().unwrap();
    let bin = deploy["bin"][0]["name"].as_str().unwrap();
    let (image_bin, _) = container_command();
    let copies = container_one("COPY");
    assert!(
        copies.contains(&format!("--from=build /src/target/release/{bin} {image_bin}")),
        "the image's {image_bin} is not cargo's target/release/{bin}: {copies:?}"
    );
    assert!(copies.contains(&format!("configs {}", CONFIGS_INSTALLED.trim_end_matches('/'))));
    assert!(repo().join("configs").is_dir());
    // The same binary path on every host.
    for (bin, cmd) in all_commands() {
        assert_eq!(bin, image_bin, "{}", cmd.file);
    }
}

#[test]
fn every_command_line_is_one_the_binary_takes() {
    let mut not_checked = Vec::new();
    for (_, cmd) in all_commands() {
        not_checked.extend(check_against_binary(&cmd));
    }
    if !not_checked.is_empty() {
        eprintln!(
            "not checked (this binary was built without --features zenoh): {}",
            not_checked.join("; ")
        );
    }
}

#[test]
fn ports_agree_everywhere_and_with_the_binary() {
    let k8s = K8s::load();
    let cmds = all_commands();
    let listens: Vec<u16> = cmds
        .iter()
        .filter_map(|(_, c)| c.value("--listen").map(|e| endpoint(e).1))
        .collect();
    let connects: Vec<(String, u16)> = cmds
        .iter()
        .filter_map(|(_, c)| c.value("--connect").map(endpoint))
        .map(|(h, p)| (h.to_string(), p))
        .collect();
    assert_eq!(listens.len(), 3, "image, systemd and Kubernetes learners listen");
    assert_eq!(connects.len(), 2, "systemd and Kubernetes actors connect");
    let port = listens[0];
    assert!(listens.iter().all(|p| *p == port), "{listens:?}");
    assert!(connects.iter().all(|(_, p)| *p == port), "{connects:?}");
    assert!(container_one("EXPOSE").contains(&port.to_string()));

    // The Service carries that port to the learner's named container port; actors dial the Service.
    let svc = &k8s.service()["spec"];
    let svc_port = &svc["ports"][0];
    assert_eq!(svc_port["port"].as_i64(), Some(port as i64));
    let (_, learner) = pod(k8s.learner());
    let cport = &learner["ports"][0];
    assert_eq!(cport["containerPort"].as_i64(), Some(port as i64));
    assert_eq!(svc_port["targetPort"].as_str(), cport["name"].as_str());
    let labels = &k8s.learner()["spec"]["template"]["metadata"]["labels"];
    for (k, v) in svc["selector"].as_hash().expect("a selector") {
        assert_eq!(
            &labels[k.as_str().unwrap()],
            v,
            "the Service selects the learner's pod"
        );
    }
    let service_name = k8s.service()["metadata"]["name"].as_str().unwrap();
    assert!(
        connects.iter().any(|(h, _)| h == service_name),
        "the actor pods dial the Service {service_name}: {connects:?}"
    );

    // Where the binary states a default endpoint, the files use its port.
    for sub in ["train", "actors"] {
        let help = String::from_utf8_lossy(&hive(&[sub, "--help"]).stdout).to_string();
        for (i, _) in help.match_indices("tcp/") {
            let tail: String = help[i..]
                .chars()
                .take_while(|c| !c.is_whitespace() && *c != ']' && *c != ')' && *c != '`')
                .collect();
            if let Some(p) = tail.rsplit_once(':').and_then(|(_, p)| p.parse::<u16>().ok()) {
                assert_eq!(p, port, "`hive {sub} --help` names {tail}");
            }
        }
    }
}

#[test]
fn volumes_are_where_the_binary_writes_and_dev_shm_fits_the_run() {
    let k8s = K8s::load();
    let workdir = container_one("WORKDIR").last().cloned().expect("a WORKDIR");
    for unit in ["hive-learner.service", "hive-actors.service"] {
        assert_eq!(unit_value(unit, "WorkingDirectory"), workdir, "{unit}");
    }
    let learner_cmd = k8s.command(k8s.learner(), "deploy/k8s/learner.yaml");
    let config = learner_cmd.config().expect("the learner runs a config");
    let learner_actors = learner_cmd.value("--actors").expect("--actors");
    let (learner_pod, learner) = pod(k8s.learner());
    let runs = volume_at(learner_pod, learner, &workdir);
    assert!(
        !runs["persistentVolumeClaim"].is_badvalue(),
        "runs outlive the pod"
    );

    // The pods run as the image's user, and their volumes are its group's.
    let uid = container_one("RUN")
        .iter()
        .find_map(|r| {
            r.split_once("--uid ")
                .and_then(|(_, t)| t.split_whitespace().next())
        })
        .map(|u| u.parse::<i64>().expect("a numeric uid"))
        .expect("the image makes its user with --uid");
    for w in [k8s.learner(), k8s.actors()] {
        let sc = &pod(w).0["securityContext"];
        assert_eq!(sc["runAsUser"].as_i64(), Some(uid), "{sc:?}");
        assert_eq!(sc["fsGroup"].as_i64(), Some(uid), "{sc:?}");
    }

    // /dev/shm (the binary's own constant) is memory, at least what `hive train` checks for.
    let actors_cmd = k8s.command(k8s.actors(), "deploy/k8s/actors.yaml");
    let actors_count = actors_cmd.value("--count").expect("--count");
    for (w, actors) in [(k8s.learner(), learner_actors), (k8s.actors(), actors_count)] {
        let (spec, c) = pod(w);
        let shm = &volume_at(spec, c, SHM_DIR)["emptyDir"];
        assert_eq!(shm["medium"].as_str(), Some("Memory"));
        let limit = quantity_bytes(shm["sizeLimit"].as_str().expect("a sizeLimit"));
        let needed = shm_needed(&config, actors);
        assert!(
            limit >= needed,
            "{SHM_DIR} of {} actors: sizeLimit {limit} bytes < the {needed} `hive config shm` prints",
            actors
        );
        // An emptyDir of medium Memory counts against the container's memory limit.
        let memory = quantity_bytes(
            c["resources"]["limits"]["memory"]
                .as_str()
                .expect("a memory limit"),
        );
        assert!(
            memory > limit,
            "memory limit {memory} leaves nothing beside {SHM_DIR}"
        );
    }
}

#[test]
fn quantities_read_as_kubernetes_reads_them() {
    assert_eq!(quantity_bytes("64Mi"), 64 << 20);
    assert_eq!(quantity_bytes("1G"), 1_000_000_000);
    assert_eq!(quantity_bytes("1048576"), 1 << 20);
}
