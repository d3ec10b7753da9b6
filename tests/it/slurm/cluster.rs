//! A one-node Slurm cluster of the test's own: munged, slurmctld and slurmd with their own key,
//! configuration, state and free ports, so a system Slurm or munge (running or not) is never
//! touched. They talk over loopback (every address they are given is 127.0.0.1), but listen on
//! every interface: Slurm's option to bind one address (`CommunicationParameters=NoInAddrAny`)
//! binds what the host name resolves to, which need not be 127.0.0.1 (a Debian install maps it
//! to 127.0.1.1); the per-test munge key keeps anyone else out.

use std::fs::{self, File, OpenOptions};
use std::io::{Read, Write};
use std::net::TcpListener;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::in_ci;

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
pub fn tools() -> Option<Vec<PathBuf>> {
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

pub fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) -> bool {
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
/// A partition beside the default one, to see that a job went where it was sent.
pub const OTHER_PARTITION: &str = "other";

/// A one-node cluster of its own. Dropping it cancels every job and stops the daemons, so a
/// failing or panicking test leaves nothing running.
pub struct Cluster {
    dir: tempfile::TempDir,
    tools: Vec<PathBuf>,
    daemons: Vec<(&'static str, Child)>,
}

impl Cluster {
    fn tool(&self, name: &str) -> &Path {
        &self.tools[TOOLS.iter().position(|t| *t == name).unwrap()]
    }

    pub fn path(&self, p: &str) -> PathBuf {
        self.dir.path().join(p)
    }

    /// A Slurm client command of this cluster, with none of the caller's Slurm settings (the
    /// test may itself run inside a Slurm job).
    pub fn command(&self, program: &Path) -> Command {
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
    pub fn logs(&self) -> String {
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

    /// Starts munged, slurmctld and slurmd, and waits until the node takes jobs.
    pub fn start(tools: Vec<PathBuf>) -> Cluster {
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
        let socket = c.start_munged();
        fs::write(c.path("slurm.conf"), c.slurm_conf(&socket)).unwrap();
        let mut ctld = c.command(c.tool("slurmctld"));
        ctld.args(["-D", "-i"]);
        c.spawn("slurmctld", ctld);
        let mut slurmd = c.command(c.tool("slurmd"));
        slurmd.args(["-D", "-N", NODE]);
        c.spawn("slurmd", slurmd);
        let sinfo = c.tool("sinfo").to_path_buf();
        let idle = wait_until("the node idle", Duration::from_secs(60), || {
            c.command(&sinfo)
                .args(["-h", "-N", "-o", "%t"])
                .output()
                .is_ok_and(|o| {
                    // One line per partition the node is in.
                    let states = String::from_utf8_lossy(&o.stdout).into_owned();
                    !states.trim().is_empty() && states.lines().all(|l| l.trim() == "idle")
                })
        });
        assert!(idle, "the cluster did not come up:\n{}", c.logs());
        c
    }

    /// munged with a fresh random key; returns its socket.
    fn start_munged(&mut self) -> PathBuf {
        let mut key = vec![0u8; 1024];
        File::open("/dev/urandom")
            .unwrap()
            .read_exact(&mut key)
            .unwrap();
        let key_file = self.path("munge/munge.key");
        OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o400)
            .open(&key_file)
            .unwrap()
            .write_all(&key)
            .unwrap();
        let socket = self.path("munge/munge.socket");
        let file_arg = |flag: &str, p: &str| format!("--{flag}={}", self.path(p).display());
        let mut munged = Command::new(self.tool("munged"));
        munged.args([
            "--foreground".to_string(),
            file_arg("socket", "munge/munge.socket"),
            file_arg("key-file", "munge/munge.key"),
            file_arg("log-file", "log/munged.log"),
            file_arg("pid-file", "munge/munged.pid"),
            file_arg("seed-file", "munge/munged.seed"),
        ]);
        self.spawn("munged", munged);
        let up = wait_until("munged's socket", Duration::from_secs(10), || {
            socket.exists()
        });
        assert!(up, "munged did not start:\n{}", self.logs());
        socket
    }

    /// One node of every core, one partition; free ports, every file under the cluster's
    /// folder, no cgroups, accounting or MPI.
    fn slurm_conf(&self, munge_socket: &Path) -> String {
        let (ctld_port, d_port) = free_ports();
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let dir = self.dir.path().display().to_string();
        format!(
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
PartitionName={OTHER_PARTITION} Nodes={NODE} MaxTime=INFINITE State=UP
",
            host = short_hostname(),
            socket = munge_socket.display(),
        )
    }

    /// `scontrol show job ID`, one line per job (an array: per task).
    pub fn job_info(&self, id: &str) -> String {
        let o = self
            .command(self.tool("scontrol"))
            .args(["show", "job", "-o", id])
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// Every job still in the queue.
    pub fn queued(&self) -> Vec<String> {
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
