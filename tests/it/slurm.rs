//! The Slurm pipeline of `deploy/slurm/` on a real one-node cluster: munged, slurmctld and
//! slurmd started by the test, with their own key, configuration, state and free ports, so a
//! system Slurm or munge (running or not) is never touched. They talk over loopback (every
//! address they are given is 127.0.0.1), but listen on every interface: Slurm's option to bind
//! one address (`CommunicationParameters=NoInAddrAny`) binds what the host name resolves to,
//! which need not be 127.0.0.1 (a Debian install maps it to 127.0.1.1); the per-test munge
//! key keeps anyone else out. The pipeline runs the tiny model over the sample photos and must
//! give `reconstruct`'s bytes; submitted again, it redoes nothing and gives them again; a
//! one-chunk plan, a missing photo and a failing plan are run too.
//!
//! Needs Slurm and munge (Debian: `apt-get install slurm-wlm munge`) and root (slurmd runs the
//! jobs as their user); without them a loud skip, or a failure under `CI=true`.

use std::fs::{self, File, OpenOptions};
use std::io::Read;
use std::net::TcpListener;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{davggt_cmd, in_ci, json};
use crate::stages::{SETTINGS, assert_same_results, model, ok, samples};

const TOOLS: [&str; 8] = [
    "munged",
    "slurmctld",
    "slurmd",
    "sbatch",
    "squeue",
    "scancel",
    "sinfo",
    "scontrol",
];

/// Where Debian puts the daemons (`/usr/sbin`, often off a user's `PATH`) and `PATH`.
fn find_tool(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/sbin", "/usr/local/sbin", "/sbin"].map(PathBuf::from))
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// Every Slurm and munge program the test needs, by name; `None` (a loud skip, or a failure
/// under `CI=true`) when one is missing or the test does not run as root.
fn tools() -> Option<Vec<PathBuf>> {
    let found: Vec<_> = TOOLS.iter().map(|t| (t, find_tool(t))).collect();
    let missing: Vec<_> = found
        .iter()
        .filter(|(_, p)| p.is_none())
        .map(|(t, _)| **t)
        .collect();
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    let why = if !missing.is_empty() {
        format!(
            "{} not found (Debian: apt-get install slurm-wlm munge)",
            missing.join(", ")
        )
    } else if !root {
        "not root (slurmd must run as root to start jobs)".to_string()
    } else {
        return Some(found.into_iter().map(|(_, p)| p.unwrap()).collect());
    };
    if in_ci() {
        panic!("the Slurm test cannot run: {why} (CI=true requires it)");
    }
    eprintln!("SKIPPED: the Slurm test: {why}");
    None
}

/// Two free TCP ports on loopback (bound at once, so they differ, then released for the daemons).
fn free_ports() -> (u16, u16) {
    let a = TcpListener::bind("127.0.0.1:0").unwrap();
    let b = TcpListener::bind("127.0.0.1:0").unwrap();
    (
        a.local_addr().unwrap().port(),
        b.local_addr().unwrap().port(),
    )
}

/// The short host name: slurmctld runs only on a host its `SlurmctldHost` names.
fn short_hostname() -> String {
    let h = fs::read_to_string("/proc/sys/kernel/hostname").unwrap();
    h.trim().split('.').next().unwrap().to_string()
}

fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    eprintln!("{what}: not within {limit:?}");
    false
}

const NODE: &str = "davggt0";

/// A one-node cluster of its own. Dropping it cancels every job and stops the daemons, so a
/// failing or panicking test leaves nothing running.
struct Cluster {
    dir: tempfile::TempDir,
    tools: Vec<PathBuf>,
    daemons: Vec<(&'static str, Child)>,
}

impl Cluster {
    fn tool(&self, name: &str) -> &Path {
        &self.tools[TOOLS.iter().position(|t| *t == name).unwrap()]
    }

    fn path(&self, p: &str) -> PathBuf {
        self.dir.path().join(p)
    }

    /// A Slurm client command of this cluster, with none of the caller's Slurm settings (the
    /// test may itself run inside a Slurm job).
    fn command(&self, program: &Path) -> Command {
        let mut c = Command::new(program);
        for (k, _) in std::env::vars_os() {
            let k = k.to_string_lossy();
            if ["SLURM_", "SBATCH_", "SALLOC_", "SRUN_"]
                .iter()
                .any(|p| k.starts_with(p))
            {
                c.env_remove(&*k);
            }
        }
        c.env("SLURM_CONF", self.path("slurm.conf"));
        c
    }

    fn spawn(&mut self, name: &'static str, mut c: Command) {
        let log = File::create(self.path(&format!("log/{name}.out"))).unwrap();
        c.stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log);
        // Should the test process itself be killed (no Drop then), the daemons go with it.
        #[cfg(target_os = "linux")]
        {
            use std::os::unix::process::CommandExt;
            // SAFETY: prctl is async-signal-safe, as pre_exec requires.
            unsafe {
                c.pre_exec(|| {
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                    Ok(())
                });
            }
        }
        let child = c.spawn().unwrap_or_else(|e| panic!("starting {name}: {e}"));
        self.daemons.push((name, child));
    }

    /// The daemons' output and logs, for a failure's message.
    fn logs(&self) -> String {
        let mut s = String::new();
        let mut files: Vec<_> = fs::read_dir(self.path("log"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        for f in files {
            let text = fs::read_to_string(&f).unwrap_or_default();
            let tail: Vec<_> = text.lines().rev().take(15).collect();
            s += &format!("--- {}\n", f.display());
            for l in tail.into_iter().rev() {
                s += l;
                s.push('\n');
            }
        }
        s
    }

    fn start(tools: Vec<PathBuf>) -> Cluster {
        let dir = tempfile::Builder::new()
            .prefix("davggt-slurm")
            .tempdir()
            .unwrap();
        // munged wants every folder above its socket searchable by all.
        fs::set_permissions(dir.path(), fs::Permissions::from_mode(0o755)).unwrap();
        let mut c = Cluster {
            dir,
            tools,
            daemons: Vec::new(),
        };
        for d in ["munge", "state", "spool", "log"] {
            fs::create_dir(c.path(d)).unwrap();
        }
        let mut key = vec![0u8; 1024];
        File::open("/dev/urandom")
            .unwrap()
            .read_exact(&mut key)
            .unwrap();
        let key_file = c.path("munge/munge.key");
        std::io::Write::write_all(
            &mut OpenOptions::new()
                .write(true)
                .create_new(true)
                .mode(0o400)
                .open(&key_file)
                .unwrap(),
            &key,
        )
        .unwrap();
        let socket = c.path("munge/munge.socket");
        let mut munged = Command::new(c.tool("munged"));
        munged
            .arg("--foreground")
            .arg(format!("--socket={}", socket.display()))
            .arg(format!("--key-file={}", key_file.display()))
            .arg(format!("--log-file={}", c.path("log/munged.log").display()))
            .arg(format!(
                "--pid-file={}",
                c.path("munge/munged.pid").display()
            ))
            .arg(format!(
                "--seed-file={}",
                c.path("munge/munged.seed").display()
            ));
        c.spawn("munged", munged);
        assert!(
            wait_until("munged's socket", Duration::from_secs(10), || socket
                .exists()),
            "munged did not start:\n{}",
            c.logs()
        );

        let (ctld_port, d_port) = free_ports();
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let dir = c.dir.path().display().to_string();
        let conf = format!(
            "ClusterName=davggt-test
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={socket}
StateSaveLocation={dir}/state
SlurmdSpoolDir={dir}/spool
SlurmctldPidFile={dir}/slurmctld.pid
SlurmdPidFile={dir}/slurmd.pid
SlurmctldLogFile={dir}/log/slurmctld.log
SlurmdLogFile={dir}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=1
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SlurmdParameters=config_overrides
ReturnToService=2
MinJobAge=600
NodeName={NODE} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=1000 State=UNKNOWN
PartitionName=test Nodes={NODE} Default=YES MaxTime=INFINITE State=UP
",
            host = short_hostname(),
            socket = socket.display(),
        );
        fs::write(c.path("slurm.conf"), conf).unwrap();
        let ctld = c.command(c.tool("slurmctld"));
        c.spawn("slurmctld", {
            let mut ctld = ctld;
            ctld.args(["-D", "-i"]);
            ctld
        });
        let mut slurmd = c.command(c.tool("slurmd"));
        slurmd.args(["-D", "-N", NODE]);
        c.spawn("slurmd", slurmd);
        let sinfo = c.tool("sinfo").to_path_buf();
        let idle = wait_until("the node idle", Duration::from_secs(60), || {
            c.command(&sinfo)
                .args(["-h", "-N", "-o", "%t"])
                .output()
                .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle")
        });
        assert!(idle, "the cluster did not come up:\n{}", c.logs());
        c
    }

    /// Every job still in the queue.
    fn queued(&self) -> Vec<String> {
        let o = self
            .command(self.tool("squeue"))
            .args(["-h", "-o", "%A"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout)
            .split_whitespace()
            .map(str::to_string)
            .collect()
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let jobs = self.queued();
        if !jobs.is_empty() {
            let _ = self.command(self.tool("scancel")).args(&jobs).status();
            wait_until("the cancelled jobs gone", Duration::from_secs(10), || {
                self.queued().is_empty()
            });
        }
        // The client daemons first, munged (which they authenticate through) last.
        for (name, child) in self.daemons.iter_mut().rev() {
            // SAFETY: a signal to our own child, which has not been waited for yet.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
            let t0 = Instant::now();
            while child.try_wait().ok().flatten().is_none() {
                if t0.elapsed() > Duration::from_secs(10) {
                    eprintln!("{name} ignored SIGTERM; killing it");
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

/// One of the stages test's settings (`--size`, `--seed`, …).
fn setting(name: &str) -> &'static str {
    let i = SETTINGS.iter().position(|s| *s == name).unwrap();
    SETTINGS[i + 1]
}

/// `davggt reconstruct` of the photos into `out` with the stages test's settings but
/// `--chunk-size`; returns the chunk count.
fn reconstruct(model: &[String], out: &Path, chunk_size: &str) -> u64 {
    let (s, o) = (samples().display().to_string(), out.display().to_string());
    let mut args = vec!["reconstruct", &s, "--out", &o, "--no-progress"];
    for pair in SETTINGS.chunks(2) {
        args.push(pair[0]);
        args.push(if pair[0] == "--chunk-size" {
            chunk_size
        } else {
            pair[1]
        });
    }
    args.extend(model.iter().map(String::as_str));
    ok(&crate::common::davggt(&args));
    json(&out.join("summary.json"))["chunk_count"]
        .as_u64()
        .unwrap()
}

/// `deploy/slurm/submit.sh WORK OUT PHOTO` with the tiny model and the stages test's settings,
/// `vars` (`CHUNK_SIZE`, `CHUNKS_PER_TASK`, …) set on top.
fn submit(
    c: &Cluster,
    model: &[String],
    (work, out, photos): (&Path, &Path, &Path),
    vars: &[(&str, &str)],
) -> Output {
    assert_eq!((&*model[0], &*model[2]), ("--config", "--weights"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/slurm/submit.sh");
    let mut cmd = c.command(&script);
    // The jobs get davggt's test environment (offline, no weights of the caller's).
    let env = davggt_cmd();
    for (k, v) in env.get_envs() {
        match v {
            Some(v) => cmd.env(k, v),
            None => cmd.env_remove(k),
        };
    }
    // None of the caller's settings of the script's variables.
    for v in script_variables(&script) {
        cmd.env_remove(v);
    }
    cmd.env("DAVGGT", env!("CARGO_BIN_EXE_davggt"))
        .env("CONFIG", &model[1])
        .env("WEIGHTS", &model[3])
        .env("GPUS_PER_TASK", "0")
        .env("DEVICE_ARGS", format!("--device {}", setting("--device")))
        .env(
            "PLAN_ARGS",
            format!("--size {} --seed {}", setting("--size"), setting("--seed")),
        )
        .envs(vars.iter().copied())
        .arg(work)
        .arg(out)
        .arg(photos)
        .output()
        .unwrap()
}

/// The variables `submit.sh`'s header lists (`#   NAME[, NAME]  what it is`).
fn script_variables(script: &Path) -> Vec<String> {
    let text = fs::read_to_string(script).unwrap();
    let header = text.split("# Variables").nth(1).unwrap();
    let names: Vec<String> = header
        .lines()
        .skip(1)
        .take_while(|l| l.starts_with("#   "))
        .flat_map(|l| {
            l[4..]
                .split_whitespace()
                .map(|w| w.trim_end_matches(','))
                .take_while(|w| {
                    !w.is_empty() && w.bytes().all(|b| b.is_ascii_uppercase() || b == b'_')
                })
                .map(str::to_string)
                .collect::<Vec<_>>()
        })
        .collect();
    assert!(
        names.len() > 10 && names.iter().any(|n| n == "DAVGGT"),
        "{names:?}"
    );
    names
}

/// Waits until the cluster's queue is empty; false after the time limit.
fn wait_for_queue(c: &Cluster) -> bool {
    let t0 = Instant::now();
    let done = wait_until("the pipeline", Duration::from_secs(240), || {
        c.queued().is_empty()
    });
    eprintln!("the pipeline took {:.1} s", t0.elapsed().as_secs_f64());
    done
}

/// Every job's log, for a failure's message.
fn all_job_logs(work: &Path) -> String {
    let mut jobs = String::new();
    if let Ok(rd) = fs::read_dir(work.join("slurm/logs")) {
        for e in rd {
            let p = e.unwrap().path();
            let text = fs::read_to_string(&p).unwrap_or_default();
            jobs += &format!("--- {}\n{text}\n", p.display());
        }
    }
    jobs
}

/// [`submit`] of the sample photos, then waits for the results; panics with every log when
/// they did not come.
fn submit_and_wait(c: &Cluster, model: &[String], work: &Path, out: &Path, vars: &[(&str, &str)]) {
    eprintln!("{}", ok(&submit(c, model, (work, out, &samples()), vars)));
    let done = wait_for_queue(c);
    if !(done && out.join("summary.json").is_file()) {
        panic!(
            "no results in {} (queue empty: {done})\n{}\n{}",
            out.display(),
            all_job_logs(work),
            c.logs()
        );
    }
}

/// Every job log of one kind (`plan`, `chunks`, `merge`), concatenated.
fn job_logs(work: &Path, kind: &str) -> String {
    let mut names: Vec<_> = fs::read_dir(work.join("slurm/logs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!("{kind}-"))
        })
        .collect();
    names.sort();
    names
        .iter()
        .map(|p| fs::read_to_string(p).unwrap())
        .collect()
}

#[test]
fn slurm_pipeline_gives_reconstructs_bytes_and_resubmits_to_no_work() {
    let Some(m) = model() else {
        return;
    };
    let Some(tools) = tools() else {
        return;
    };
    let t0 = Instant::now();
    let cluster = Cluster::start(tools);
    eprintln!("the cluster came up in {:.1} s", t0.elapsed().as_secs_f64());
    let t = cluster.path("run");
    fs::create_dir(&t).unwrap();

    // 8 photos in 4 chunks, 2 chunks per array task: chunks 1-2 and 3.
    let direct = t.join("direct");
    let chunk_size = setting("--chunk-size");
    assert_eq!(reconstruct(&m, &direct, chunk_size), 4);
    let (work, out) = (t.join("work"), t.join("out"));
    let four = [("CHUNK_SIZE", chunk_size), ("CHUNKS_PER_TASK", "2")];
    submit_and_wait(&cluster, &m, &work, &out, &four);
    assert_same_results(&direct, &out);
    let jobs = fs::read_to_string(work.join("slurm/jobs.txt")).unwrap();
    assert!(jobs.contains("tasks=2 per_task=2"), "{jobs}");
    let kinds: Vec<_> = jobs.lines().filter_map(|l| l.split(' ').next()).collect();
    assert_eq!(
        kinds,
        ["plan", "fanout", "chunks", "array", "merge"],
        "{jobs}"
    );
    let ran = job_logs(&work, "chunks");
    for k in 1..4 {
        let n = ran.matches(&format!("chunk {k}: ")).count();
        assert_eq!(n, 1, "chunk {k} ran {n} times:\n{ran}");
    }
    assert!(!ran.contains("already done"), "{ran}");

    // Submitted again (as after a failure), one chunk to a task and one task at a time: the
    // plan and every chunk are kept, and the merge writes the same results.
    let again = t.join("again");
    fs::remove_dir_all(work.join("slurm/logs")).unwrap();
    let throttled = [
        ("CHUNK_SIZE", chunk_size),
        ("CHUNKS_PER_TASK", "1"),
        ("MAX_PARALLEL", "1"),
    ];
    submit_and_wait(&cluster, &m, &work, &again, &throttled);
    let planned = job_logs(&work, "plan");
    assert!(planned.contains("already holds this plan"), "{planned}");
    let jobs = fs::read_to_string(work.join("slurm/jobs.txt")).unwrap();
    assert!(jobs.contains("tasks=3 per_task=1"), "{jobs}");
    let skipped = job_logs(&work, "chunks");
    assert_eq!(skipped.matches("already done").count(), 3, "{skipped}");
    assert_same_results(&direct, &again);

    // One chunk (the plan runs it): no array, the merge straight after the plan.
    let (direct1, work1, out1) = (t.join("direct1"), t.join("work1"), t.join("out1"));
    assert_eq!(reconstruct(&m, &direct1, "8"), 1);
    submit_and_wait(&cluster, &m, &work1, &out1, &[("CHUNK_SIZE", "8")]);
    let jobs = fs::read_to_string(work1.join("slurm/jobs.txt")).unwrap();
    assert!(jobs.contains("array none"), "{jobs}");
    assert_same_results(&direct1, &out1);

    // A photo that does not exist: refused by name before anything is submitted.
    let (work2, out2) = (t.join("work2"), t.join("out2"));
    let missing = t.join("no-such-photo.png");
    let o = submit(&cluster, &m, (&work2, &out2, &missing), &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("no-such-photo.png"),
        "{err}"
    );
    assert!(cluster.queued().is_empty() && !work2.exists());

    // A plan that fails (a folder without photos): the jobs after it leave the queue rather
    // than wait for it forever, and nothing is written.
    let empty = t.join("empty");
    fs::create_dir(&empty).unwrap();
    ok(&submit(&cluster, &m, (&work2, &out2, &empty), &[]));
    assert!(
        wait_for_queue(&cluster),
        "jobs left waiting on a failed plan"
    );
    assert!(!out2.exists() && !work2.join("plan.json").exists());
    let planned = job_logs(&work2, "plan");
    assert!(planned.contains("error"), "{}", all_job_logs(&work2));
    assert_eq!(job_logs(&work2, "fanout"), "", "the fan-out job ran");
}

/// Every variable the scripts read is in `submit.sh`'s header, and every one listed there is
/// read (those the scripts set for each other, `DAVGGT_*`, and Slurm's own, `SLURM_*`, aside).
#[test]
fn submit_sh_documents_every_variable_it_reads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/slurm");
    let listed = script_variables(&dir.join("submit.sh"));
    let mut read = std::collections::BTreeSet::new();
    for e in fs::read_dir(&dir).unwrap() {
        let text = fs::read_to_string(e.unwrap().path()).unwrap();
        for part in text.split("${").skip(1) {
            let name: String = part
                .chars()
                .take_while(|c| c.is_ascii_uppercase() || *c == '_')
                .collect();
            if !name.is_empty() && !name.starts_with("SLURM_") && !name.starts_with("DAVGGT_") {
                read.insert(name);
            }
        }
    }
    let listed: std::collections::BTreeSet<_> = listed.into_iter().collect();
    assert_eq!(read, listed, "read by the scripts vs listed in submit.sh");
}
