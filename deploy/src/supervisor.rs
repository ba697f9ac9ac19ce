//! The launcher and supervisor: one learner and N actors, all `current_exe()` in their roles.
//!
//! - Children are spawned before the parent creates any iceoryx2 object, and every later spawn
//!   (restarts) marks inherited descriptors close-on-exec first: iceoryx2 does not set `O_CLOEXEC`, so
//!   a child would otherwise inherit the parent's node-monitor files and sockets.
//! - Children get their own process group (a terminal's Ctrl-C reaches only the supervisor, which
//!   stops them in order: actors first, so their goodbyes are acknowledged, then the learner) and
//!   `PR_SET_PDEATHSIG = SIGTERM` (a SIGKILLed supervisor does not leave orphans running).
//! - A crashed actor is restarted with exponential back-off up to a limit; an actor whose heartbeats
//!   stop for longer than the deadline is killed and restarted. A learner that dies ends the run, or,
//!   with [`Plan::learner_restart`], is started again (back-off and limit likewise) in the next
//!   generation from the run's newest checkpoint, while the actors keep running and connect to it
//!   (`hive_actor::reconnect`); until they said hello to it their connect deadline applies.
//! - [`Plan::chaos`] (`hive soak`) SIGKILLs actors and the learner on a schedule.
//! - At the end nothing of the run is left in `/dev/shm`.

use hive_common::shm::ports::{ControlSubscriber, IoxListener, IoxNode, node, open_control};
use hive_common::shm::resources::{self, Cleanup, SHM_DIR};
use hive_common::shm::{ControlKind, RunId, ServiceNames};
use std::io::Read;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy)]
pub struct RestartPolicy {
    /// Restarts allowed per actor before the run is given up.
    pub max_restarts: u32,
    pub initial_backoff: Duration,
    pub max_backoff: Duration,
}

impl RestartPolicy {
    fn backoff(&self, restarts: u32) -> Duration {
        let f = 1u32 << restarts.saturating_sub(1).min(16);
        (self.initial_backoff * f).min(self.max_backoff)
    }
}

/// How a learner that died is started again.
pub struct LearnerRestart {
    pub policy: RestartPolicy,
    /// The arguments of the learner's start in `generation` (1 for the first restart), or why it
    /// cannot be restarted (e.g. no checkpoint yet).
    pub args: Box<dyn Fn(u32) -> Result<Vec<String>, String>>,
}

/// What to start and how to watch it.
pub struct Plan {
    pub run: RunId,
    pub learner_args: Vec<String>,
    /// Arguments of actor `id`'s `incarnation`-th start, connecting to the learner's `generation`.
    pub actor_args: Box<dyn Fn(u32, u64, u32) -> Vec<String>>,
    pub actors: u32,
    pub restart: RestartPolicy,
    pub heartbeat_timeout: Duration,
    /// How long children may take to connect (open services, hello).
    pub connect_timeout: Duration,
    /// Run this long after every actor said hello.
    pub run_for: Duration,
    /// The learner ends the run: its successful exit is `Finished` (training), not a failure (bench).
    pub learner_finishes: bool,
    /// When (after start) to take the middle RSS sample (the soak compares it with the end).
    pub rss_mark: Duration,
    /// When (after start) to begin counting the children's CPU time (the learner's warm-up).
    pub cpu_from: Duration,
    /// How long the learner may take from SIGTERM to its exit (its stop checkpoint) before SIGKILL.
    pub learner_grace: Duration,
    /// `None`: the learner's death ends the run.
    pub learner_restart: Option<LearnerRestart>,
    /// Faults to make on purpose (`hive soak`).
    pub chaos: Option<crate::chaos::Schedule>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopReason {
    Finished,
    Signal,
    Fatal(String),
}

/// One child process (an actor incarnation or the learner).
#[derive(Debug, Clone)]
pub struct ProcReport {
    pub role: &'static str,
    pub id: u32,
    pub incarnation: u64,
    pub pid: u32,
    pub rss_start_kb: u64,
    pub rss_mark_kb: u64,
    pub rss_end_kb: u64,
    pub exit: String,
}

#[derive(Debug, Clone)]
pub struct SupervisorReport {
    pub reason: StopReason,
    pub learner_stdout: String,
    pub processes: Vec<ProcReport>,
    pub restarts: u32,
    pub hung_killed: u32,
    pub crashed: u32,
    /// Learners started again after one died.
    pub learner_restarts: u32,
    /// The processes' memory and the run's shared memory at the RSS mark and when the run ended.
    pub usage_mark: Option<Usage>,
    pub usage_end: Option<Usage>,
    pub stale_cleanup: Cleanup,
    /// Files of this run still present after shutdown (should be 0).
    pub files_left: usize,
    pub run_s: f64,
    pub shutdown_s: f64,
    /// CPU seconds (user + system) all children and the supervisor used from `cpu_from` to the stop,
    /// and that window.
    pub cpu_s: f64,
    pub cpu_window_s: f64,
}

/// What the supervisor knows at one moment, for a progress display (see [`supervise_with`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Time since every actor first said hello; `None` while they connect.
    pub running: Option<Duration>,
    /// How long the plan runs after that.
    pub run_for: Duration,
    pub actors: u32,
    /// Actors with a live process, and of those the ones whose current incarnation said hello.
    pub alive: u32,
    pub ready: u32,
    pub restarts: u32,
    pub hung_killed: u32,
    pub crashed: u32,
    /// Learners started again after one died.
    pub learner_restarts: u32,
}

/// RSS of the live processes by role, and the bytes of the run's files in `/dev/shm`, at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Usage {
    pub learner_rss_kb: u64,
    pub actors_rss_kb: u64,
    pub shm_bytes: u64,
}

/// How often [`supervise_with`] calls its hook.
pub const TICK_EVERY: Duration = Duration::from_millis(250);

/// `/proc/<pid>/status` VmRSS in kB.
pub fn rss_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// `/proc/<pid>/stat` utime + stime in clock ticks.
pub fn cpu_ticks(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = s.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    // after the command name: state(0) ppid(1) ... utime(11) stime(12)
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// The bytes of `run`'s files in `/dev/shm`.
pub fn shm_bytes(run: &RunId) -> u64 {
    resources::run_files(run)
        .iter()
        .filter(|p| p.starts_with(SHM_DIR))
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum()
}

fn usage(run: &RunId, slots: &[Slot], learner: &Proc) -> Usage {
    let rss = |p: &Proc| p.child.as_ref().and_then(|c| rss_kb(c.id())).unwrap_or(0);
    Usage {
        learner_rss_kb: rss(learner),
        actors_rss_kb: slots.iter().filter_map(|s| s.proc.as_ref()).map(rss).sum(),
        shm_bytes: shm_bytes(run),
    }
}

fn clock_ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 { t as f64 } else { 100.0 }
}

/// Mark every descriptor above stderr close-on-exec (runs in the child between fork and exec, so only
/// async-signal-safe calls).
fn cloexec_inherited() {
    // SAFETY: plain syscalls on descriptor numbers.
    unsafe {
        let r = libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, libc::CLOSE_RANGE_CLOEXEC);
        if r != 0 {
            for fd in 3..4096 {
                let fl = libc::fcntl(fd, libc::F_GETFD);
                if fl >= 0 {
                    libc::fcntl(fd, libc::F_SETFD, fl | libc::FD_CLOEXEC);
                }
            }
        }
    }
}

/// Spawn this executable with `args` in its own process group.
pub fn spawn_self(args: &[String], capture_stdout: bool) -> std::io::Result<Child> {
    let mut c = Command::new(std::env::current_exe()?);
    c.args(args)
        .stdin(Stdio::null())
        .stdout(if capture_stdout {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stderr(Stdio::inherit())
        .process_group(0);
    // SAFETY: the closure only makes async-signal-safe syscalls.
    unsafe {
        c.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            cloexec_inherited();
            Ok(())
        });
    }
    c.spawn()
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, sig) };
}

fn describe(st: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (_, Some(s)) => format!("signal {s}"),
        _ => "unknown".into(),
    }
}

struct Proc {
    child: Option<Child>,
    stdout: Option<std::process::ChildStdout>,
    report: ProcReport,
    spawned: Instant,
    ready: bool,
    last_beat: Instant,
    /// CPU ticks when counting started (0 for a process spawned after that) and last seen.
    cpu_start: Option<u64>,
    cpu_last: u64,
}

impl Proc {
    fn new(mut child: Child, role: &'static str, id: u32, incarnation: u64) -> Self {
        let pid = child.id();
        Proc {
            stdout: child.stdout.take(),
            child: Some(child),
            report: ProcReport {
                role,
                id,
                incarnation,
                pid,
                rss_start_kb: 0,
                rss_mark_kb: 0,
                rss_end_kb: 0,
                exit: String::new(),
            },
            spawned: Instant::now(),
            ready: false,
            last_beat: Instant::now(),
            cpu_start: None,
            cpu_last: 0,
        }
    }

    fn sample_cpu(&mut self, counting: bool) {
        if let Some(t) = self.child.as_ref().and_then(|c| cpu_ticks(c.id())) {
            self.cpu_last = t;
            if counting && self.cpu_start.is_none() {
                self.cpu_start = Some(t);
            }
        }
    }

    fn cpu_used(&self) -> u64 {
        self.cpu_start.map_or(0, |s| self.cpu_last.saturating_sub(s))
    }

    fn sample_rss(&mut self, mark: bool) {
        if let Some(kb) = self.child.as_ref().and_then(|c| rss_kb(c.id())) {
            if self.report.rss_start_kb == 0 {
                self.report.rss_start_kb = kb;
            }
            if mark && self.report.rss_mark_kb == 0 {
                self.report.rss_mark_kb = kb;
            }
            self.report.rss_end_kb = kb;
        }
    }

    /// `Some(status)` once the process has exited (and was reaped).
    fn poll_exit(&mut self) -> Option<String> {
        let c = self.child.as_mut()?;
        match c.try_wait() {
            Ok(Some(st)) => {
                self.child = None;
                self.report.exit = describe(st);
                Some(self.report.exit.clone())
            }
            _ => None,
        }
    }

    fn kill_now(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            self.report.exit = c
                .wait()
                .map_or("killed".into(), |st| format!("{} (killed)", describe(st)));
        }
    }
}

struct Slot {
    proc: Option<Proc>,
    /// Failures counted against the restart limit (a kill of `hive soak`'s schedule is none).
    restarts: u32,
    /// Killed by the chaos schedule: its death is not a failure of the actor.
    killed_on_purpose: bool,
    restart_at: Option<Instant>,
    incarnation: u64,
}

/// Start the plan, supervise it until `run_for` passed (or a signal / fatal error), stop everything.
pub fn supervise(plan: Plan, stop: &dyn Fn() -> bool) -> Result<SupervisorReport, String> {
    supervise_with(plan, stop, &mut |_| {})
}

/// [`supervise`], calling `on_tick` from the supervising loop about every [`TICK_EVERY`] until the
/// stop begins. Progress comes from here, not from a thread: this process forks restarted actors, and
/// a second thread holding a lock at fork time deadlocks the child before exec.
pub fn supervise_with(
    mut plan: Plan,
    stop: &dyn Fn() -> bool,
    on_tick: &mut dyn FnMut(&Tick),
) -> Result<SupervisorReport, String> {
    let stale_cleanup = resources::cleanup_stale();
    // children first: the parent has no iceoryx2 object yet, so nothing leaks into them
    let learner = spawn_self(&plan.learner_args, true).map_err(|e| format!("spawning the learner: {e}"))?;
    let mut learner = Proc::new(learner, "learner", 0, 0);
    let mut slots: Vec<Slot> = Vec::new();
    for id in 0..plan.actors {
        let c = spawn_self(&(plan.actor_args)(id, 0, 0), false)
            .map_err(|e| format!("spawning actor {id}: {e}"))?;
        slots.push(Slot {
            proc: Some(Proc::new(c, "actor", id, 0)),
            restarts: 0,
            killed_on_purpose: false,
            restart_at: None,
            incarnation: 0,
        });
    }
    let mut finished: Vec<ProcReport> = Vec::new();
    let mut sup = Watch::open(&plan.run, plan.connect_timeout, stop, &mut learner);
    let (mut restarts, mut hung_killed, mut crashed) = (0, 0, 0);
    let mut chaos = plan.chaos.take();
    // The learner's generation (how often it died), when a dead one is to be started again, and how
    // often one was.
    let (mut generation, mut learner_restart_at, mut learner_restarts) = (0u32, None::<Instant>, 0u32);
    let (mut usage_mark, mut usage_end) = (None, None);
    let t_spawn = Instant::now();
    let mut t_ready: Option<Instant> = None;
    let mut last_rss = Instant::now() - Duration::from_secs(10);
    let mut t_cpu0: Option<Instant> = None;
    let mut cpu_done: u64 = 0; // ticks of processes that already ended
    let mut self_cpu0: u64 = 0; // the supervisor's own ticks: its wake-ups are part of the cost
    let mut last_tick: Option<Instant> = None;
    let reason = loop {
        let w = match &mut sup {
            Ok(w) => w,
            Err(e) => break StopReason::Fatal(e.clone()),
        };
        if learner_restart_at.is_none() {
            w.wait_and_drain(Duration::from_millis(50), &mut slots);
        } else {
            // no learner: its control channel is the dead one's (heartbeats there say nothing)
            std::thread::sleep(Duration::from_millis(50));
        }
        let now = Instant::now();
        if stop() {
            break StopReason::Signal;
        }
        if let Some(st) = learner.poll_exit() {
            if plan.learner_finishes && st == "exit 0" {
                break StopReason::Finished;
            }
            let Some(r) = &plan.learner_restart else {
                break StopReason::Fatal(format!("the learner exited unexpectedly ({st})"));
            };
            eprintln!("hive: the learner exited unexpectedly ({st})");
            generation += 1;
            if generation > r.policy.max_restarts {
                break StopReason::Fatal(format!(
                    "the learner failed {generation} times (limit {}); giving up",
                    r.policy.max_restarts
                ));
            }
            let backoff = r.policy.backoff(generation);
            eprintln!(
                "hive: restarting the learner from the newest checkpoint in {:.1} s (restart {generation}/{})",
                backoff.as_secs_f64(),
                r.policy.max_restarts
            );
            learner_restart_at = Some(now + backoff);
            cpu_done += learner.cpu_used();
            finished.push(learner.report.clone());
            // its node cleaned up, the actors see it gone and wait for the next generation's
            w.node.try_cleanup_dead_nodes();
            for p in slots.iter_mut().filter_map(|s| s.proc.as_mut()) {
                p.ready = false;
                p.spawned = now;
            }
        }
        if let Some(r) = plan
            .learner_restart
            .as_ref()
            .filter(|_| learner_restart_at.is_some_and(|t| now >= t))
        {
            learner_restart_at = None;
            let spawned = (r.args)(generation)
                .and_then(|args| spawn_self(&args, true).map_err(|e| format!("restarting the learner: {e}")));
            match spawned {
                Ok(c) => {
                    learner = Proc::new(c, "learner", 0, generation as u64);
                    learner_restarts += 1;
                    learner.ready = t_ready.is_some();
                    if t_cpu0.is_some() {
                        learner.cpu_start = Some(0);
                    }
                    sup = Watch::open(
                        &plan.run.with_generation(generation),
                        plan.connect_timeout,
                        stop,
                        &mut learner,
                    );
                    // the actors' connect deadline runs from the new learner's services
                    let now = Instant::now();
                    for p in slots.iter_mut().filter_map(|s| s.proc.as_mut()) {
                        p.spawned = now;
                    }
                    continue;
                }
                Err(e) => break StopReason::Fatal(format!("the learner cannot be restarted: {e}")),
            }
        }
        if t_ready.is_none() && slots.iter().all(|s| s.proc.as_ref().is_some_and(|p| p.ready)) {
            t_ready = Some(now);
            learner.ready = true;
        }
        if t_cpu0.is_none() && t_ready.is_some_and(|t| now.duration_since(t) >= plan.cpu_from) {
            t_cpu0 = Some(now);
            self_cpu0 = cpu_ticks(std::process::id()).unwrap_or(0);
            for p in slots
                .iter_mut()
                .filter_map(|s| s.proc.as_mut())
                .chain(std::iter::once(&mut learner))
            {
                p.sample_cpu(true);
            }
        }
        if t_ready.is_some_and(|t| now.duration_since(t) >= plan.run_for) {
            break StopReason::Finished;
        }
        if let (Some(c), Some(t)) = (&mut chaos, t_ready) {
            for kill in c.due(now.duration_since(t)) {
                chaos_kill(kill, &mut slots, &learner);
            }
        }
        if t_ready.is_none() && now.duration_since(t_spawn) > plan.connect_timeout + Duration::from_secs(5) {
            break StopReason::Fatal(format!(
                "actors did not connect within {:.0} s",
                (plan.connect_timeout + Duration::from_secs(5)).as_secs_f64()
            ));
        }
        let mut fatal = None;
        for (id, slot) in slots.iter_mut().enumerate() {
            if let Some(p) = &mut slot.proc {
                let exited = p.poll_exit();
                let hung = exited.is_none()
                    && if p.ready {
                        now.duration_since(p.last_beat) > plan.heartbeat_timeout
                    } else {
                        now.duration_since(p.spawned) > plan.connect_timeout + Duration::from_secs(2)
                    };
                if hung {
                    eprintln!(
                        "hive: actor {id} missed its heartbeat deadline ({:.1} s); killing it",
                        plan.heartbeat_timeout.as_secs_f64()
                    );
                    p.kill_now();
                    hung_killed += 1;
                } else if let Some(st) = &exited {
                    eprintln!("hive: actor {id} exited unexpectedly ({st})");
                    crashed += 1;
                }
                if hung || exited.is_some() {
                    cpu_done += p.cpu_used();
                    finished.push(p.report.clone());
                    slot.proc = None;
                    // the limit is for an actor that keeps failing, not for the soak's own kills
                    if !std::mem::take(&mut slot.killed_on_purpose) {
                        slot.restarts += 1;
                    }
                    if slot.restarts > plan.restart.max_restarts {
                        fatal = Some(format!(
                            "actor {id} failed {} times (limit {}); giving up",
                            slot.restarts, plan.restart.max_restarts
                        ));
                        break;
                    }
                    let backoff = plan.restart.backoff(slot.restarts);
                    eprintln!(
                        "hive: restarting actor {id} in {:.1} s (failures {}/{})",
                        backoff.as_secs_f64(),
                        slot.restarts,
                        plan.restart.max_restarts
                    );
                    slot.restart_at = Some(now + backoff);
                    if let Ok(w) = &sup {
                        w.node.try_cleanup_dead_nodes(); // frees the dead actor's port slots (it is reaped)
                    }
                }
            }
            if slot.proc.is_none() && slot.restart_at.is_some_and(|t| now >= t) {
                slot.incarnation += 1;
                slot.restart_at = None;
                match spawn_self(&(plan.actor_args)(id as u32, slot.incarnation, generation), false) {
                    Ok(c) => {
                        let mut p = Proc::new(c, "actor", id as u32, slot.incarnation);
                        if t_cpu0.is_some() {
                            p.cpu_start = Some(0);
                        }
                        slot.proc = Some(p);
                        restarts += 1;
                    }
                    Err(e) => {
                        fatal = Some(format!("restarting actor {id}: {e}"));
                        break;
                    }
                }
            }
        }
        if let Some(f) = fatal {
            break StopReason::Fatal(f);
        }
        if last_tick.is_none_or(|t| now.duration_since(t) >= TICK_EVERY) {
            last_tick = Some(now);
            let live = || slots.iter().filter_map(|s| s.proc.as_ref());
            on_tick(&Tick {
                running: t_ready.map(|t| now.duration_since(t)),
                run_for: plan.run_for,
                actors: plan.actors,
                alive: live().count() as u32,
                ready: live().filter(|p| p.ready).count() as u32,
                restarts,
                hung_killed,
                crashed,
                learner_restarts,
            });
        }
        if now.duration_since(last_rss) >= Duration::from_secs(1) {
            last_rss = now;
            let mark = t_ready.is_some_and(|t| now.duration_since(t) >= plan.rss_mark);
            if mark && usage_mark.is_none() {
                usage_mark = Some(usage(&plan.run, &slots, &learner));
            }
            let started = t_ready.is_some();
            for p in slots
                .iter_mut()
                .filter_map(|s| s.proc.as_mut())
                .chain(std::iter::once(&mut learner))
            {
                if started {
                    p.sample_rss(mark);
                }
            }
        }
    };
    if t_ready.is_some() {
        usage_end = Some(usage(&plan.run, &slots, &learner));
    }
    let run_s = t_ready.map_or(0.0, |t| t.elapsed().as_secs_f64());
    let cpu_window_s = t_cpu0.map_or(0.0, |t| t.elapsed().as_secs_f64());
    for p in slots
        .iter_mut()
        .filter_map(|s| s.proc.as_mut())
        .chain(std::iter::once(&mut learner))
    {
        p.sample_cpu(false);
        cpu_done += p.cpu_used();
    }
    if t_cpu0.is_some() {
        cpu_done += cpu_ticks(std::process::id())
            .unwrap_or(0)
            .saturating_sub(self_cpu0);
    }
    let cpu_s = cpu_done as f64 / clock_ticks_per_s();

    // orderly stop: actors first (their goodbyes need the learner), then the learner
    let t_stop = Instant::now();
    for p in slots.iter_mut().filter_map(|s| s.proc.as_mut()) {
        p.sample_rss(false);
        if let Some(c) = &p.child {
            signal(c, libc::SIGTERM);
        }
    }
    learner.sample_rss(false);
    let actors_deadline = t_stop + Duration::from_secs(3);
    loop {
        if let Ok(w) = &mut sup {
            w.wait_and_drain(Duration::from_millis(10), &mut slots);
        } else {
            std::thread::sleep(Duration::from_millis(10));
        }
        let mut alive = 0;
        for p in slots.iter_mut().filter_map(|s| s.proc.as_mut()) {
            if p.child.is_some() && p.poll_exit().is_none() {
                alive += 1;
            }
        }
        if alive == 0 {
            break;
        }
        if Instant::now() >= actors_deadline {
            for p in slots.iter_mut().filter_map(|s| s.proc.as_mut()) {
                if p.child.is_some() {
                    eprintln!("hive: actor {} did not stop within 3 s; killing it", p.report.id);
                    p.kill_now();
                }
            }
            break;
        }
    }
    finished.extend(slots.iter_mut().filter_map(|s| s.proc.take()).map(|p| p.report));
    let mut learner_stdout = String::new();
    if let Some(c) = &learner.child {
        signal(c, libc::SIGTERM);
    }
    let learner_deadline = Instant::now() + plan.learner_grace;
    while learner.child.is_some() && learner.poll_exit().is_none() {
        if Instant::now() >= learner_deadline {
            eprintln!(
                "hive: the learner did not stop within {:.1} s; killing it",
                plan.learner_grace.as_secs_f64()
            );
            learner.kill_now();
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // reaped above; what it printed is still in the pipe
    if let Some(mut out) = learner.stdout.take() {
        let _ = out.read_to_string(&mut learner_stdout);
    }
    finished.push(learner.report.clone());
    drop(sup); // our own iceoryx2 objects go before the final sweep
    let _ = resources::cleanup_stale();
    resources::remove_run_files(&plan.run);
    let files_left = resources::run_files(&plan.run).len();
    Ok(SupervisorReport {
        reason,
        learner_stdout,
        processes: finished,
        restarts,
        hung_killed,
        crashed,
        learner_restarts,
        usage_mark,
        usage_end,
        stale_cleanup,
        files_left,
        run_s,
        shutdown_s: t_stop.elapsed().as_secs_f64(),
        cpu_s,
        cpu_window_s,
    })
}

/// SIGKILL what `kill` names: the learner, or one of the actors alive and connected now (none if
/// there is none).
fn chaos_kill(kill: crate::chaos::Kill, slots: &mut [Slot], learner: &Proc) {
    match kill {
        crate::chaos::Kill::Learner => {
            if let Some(c) = &learner.child {
                eprintln!("hive soak: killing the learner");
                signal(c, libc::SIGKILL);
            }
        }
        crate::chaos::Kill::Actor(draw) => {
            let live: Vec<usize> = (0..slots.len())
                .filter(|&i| {
                    slots[i]
                        .proc
                        .as_ref()
                        .is_some_and(|p| p.ready && p.child.is_some())
                })
                .collect();
            if let Some(&i) = live.get((draw % live.len().max(1) as u64) as usize) {
                let slot = &mut slots[i];
                if let Some((id, c)) = slot
                    .proc
                    .as_ref()
                    .and_then(|p| p.child.as_ref().map(|c| (p.report.id, c)))
                {
                    eprintln!("hive soak: killing actor {id}");
                    signal(c, libc::SIGKILL);
                    slot.killed_on_purpose = true;
                }
            }
        }
    }
}

/// The supervisor's own iceoryx2 objects: it reads the control channel for hellos and heartbeats.
struct Watch {
    node: IoxNode,
    _service: hive_common::shm::ports::ControlService,
    _event: hive_common::shm::ports::EventService,
    sub: ControlSubscriber,
    listener: IoxListener,
}

impl Watch {
    /// Open the control channel of `run`'s learner (in its generation), waiting up to `timeout`.
    fn open(
        run: &RunId,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
        learner: &mut Proc,
    ) -> Result<Self, String> {
        let node = node(run, "supervisor").map_err(|e| e.to_string())?;
        let names = ServiceNames::new(run);
        // the learner creates the services; stop waiting early if it died or a signal came
        let learner = std::cell::RefCell::new(learner);
        let give_up = || {
            let mut l = learner.borrow_mut();
            stop()
                || l.child
                    .as_mut()
                    .is_some_and(|c| matches!(c.try_wait(), Ok(Some(_))))
        };
        let (service, event) = open_control(&node, &names, timeout, &give_up).map_err(|e| e.to_string())?;
        Ok(Watch {
            sub: service
                .subscriber_builder()
                .create()
                .map_err(|e| format!("control subscriber: {e:?}"))?,
            listener: event
                .listener_builder()
                .create()
                .map_err(|e| format!("control listener: {e:?}"))?,
            node,
            _service: service,
            _event: event,
        })
    }

    /// Block (on the control listener) up to `timeout`, then read every hello / heartbeat.
    fn wait_and_drain(&mut self, timeout: Duration, slots: &mut [Slot]) {
        let _ = hive_common::shm::ports::wait(&self.listener, timeout);
        while let Ok(Some(s)) = self.sub.receive() {
            let m = *s.payload();
            let Ok(kind) = m.kind() else { continue };
            let Some(p) = slots.get_mut(m.actor_id as usize).and_then(|s| s.proc.as_mut()) else {
                continue;
            };
            if p.report.incarnation == m.incarnation && kind != ControlKind::Goodbye {
                p.ready = true;
                p.last_beat = Instant::now();
            }
        }
    }
}
