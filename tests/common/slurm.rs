//! A real single-node Slurm cluster for the batch tests, in a temporary folder.
//!
//! Debian's `slurm-wlm` and `munge`, run as root: a munge key made here, `munged`, `slurmctld` and `slurmd` in the
//! foreground as children of the test (so each is stopped by its own pid), `ProctrackType=proctrack/linuxproc` and
//! `TaskPlugin=task/none` (no cgroups), state, spool, logs and sockets under the folder, ports picked free. Every
//! client the test runs gets `SLURM_CONF` pointing at this cluster, and so do the jobs (sbatch exports the
//! environment). `cred_expire=5` shortens the credential lifetime, and with it the time a requeued job waits
//! before it may start again (120 s by default; Slurm refuses a restart while the old credential is revoked). With `AVATARBACK_REQUIRE_SLURM=1` a cluster that cannot start fails the test instead of skipping.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Set to 1 (CI) to make a missing or broken Slurm a test failure.
pub const REQUIRE_VAR: &str = "AVATARBACK_REQUIRE_SLURM";

/// A running cluster; dropped, it cancels its jobs and stops its daemons.
pub struct Slurm {
    dir: tempfile::TempDir,
    /// Its `slurm.conf`.
    pub conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
}

impl Slurm {
    /// Starts a cluster, or returns `None` after printing why it cannot (panics instead when CI requires Slurm).
    pub fn start() -> Option<Self> {
        match Self::try_start() {
            Ok(s) => Some(s),
            Err(why) if std::env::var(REQUIRE_VAR).is_ok_and(|v| v == "1") => {
                panic!("{REQUIRE_VAR}=1 but Slurm cannot start: {why}")
            }
            Err(why) => {
                eprintln!("skipping the Slurm test: {why} (set {REQUIRE_VAR}=1 to make this a failure)");
                None
            }
        }
    }

    fn try_start() -> Result<Self, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("slurmd must run as root here".into());
        }
        let munged = find_program("munged")?;
        let slurmctld = find_program("slurmctld")?;
        let slurmd = find_program("slurmd")?;
        for client in ["sbatch", "squeue", "scontrol", "scancel", "srun", "sinfo"] {
            find_program(client)?;
        }
        let dir = tempfile::Builder::new().prefix("avb-slurm-").tempdir().map_err(|e| e.to_string())?;
        let root = dir.path().to_path_buf();
        for sub in ["state", "spool", "log"] {
            std::fs::create_dir_all(root.join(sub)).map_err(|e| e.to_string())?;
        }
        let key = root.join("munge.key");
        std::fs::write(&key, random_bytes(1024)?).map_err(|e| e.to_string())?;
        set_mode(&key, 0o600)?;
        let socket = root.join("munge.socket");
        let conf = root.join("slurm.conf");
        std::fs::write(&conf, slurm_conf(&root, &socket)?).map_err(|e| e.to_string())?;
        let mut slurm = Slurm { dir, conf: conf.clone(), daemons: Vec::new() };
        slurm.spawn(
            "munged",
            Command::new(munged)
                .args(["-F", "-f"])
                .arg(format!("--key-file={}", key.display()))
                .arg(format!("--socket={}", socket.display()))
                .arg(format!("--pid-file={}", root.join("munged.pid").display()))
                .arg(format!("--log-file={}", root.join("log/munged.log").display()))
                .arg(format!("--seed-file={}", root.join("munged.seed").display())),
        )?;
        wait_for(Duration::from_secs(10), || socket.exists()).map_err(|_| slurm.diagnose("munged made no socket"))?;
        slurm.spawn("slurmctld", Command::new(slurmctld).arg("-D").arg("-f").arg(&conf))?;
        slurm.spawn("slurmd", Command::new(slurmd).arg("-D").arg("-f").arg(&conf).args(["-N", "localhost"]))?;
        let idle = || {
            let out = slurm.command("sinfo").args(["-h", "-o", "%t"]).output();
            out.is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle")
        };
        wait_for(Duration::from_secs(40), idle).map_err(|_| slurm.diagnose("the node never became idle"))?;
        Ok(slurm)
    }

    /// Starts a daemon in the foreground, its output in `log/<name>.out`; it is stopped when `self` drops.
    fn spawn(&mut self, name: &'static str, cmd: &mut Command) -> Result<(), String> {
        let out =
            std::fs::File::create(self.dir().join("log").join(format!("{name}.out"))).map_err(|e| e.to_string())?;
        let err = out.try_clone().map_err(|e| e.to_string())?;
        let child = cmd.stdin(Stdio::null()).stdout(out).stderr(err).spawn().map_err(|e| format!("{name}: {e}"))?;
        self.daemons.push((name, child));
        Ok(())
    }

    /// A command for a Slurm client (or anything that submits) talking to this cluster.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut cmd = Command::new(program);
        cmd.env("SLURM_CONF", &self.conf);
        cmd
    }

    /// Runs a Slurm client and returns its stdout; panics with its stderr when it fails.
    pub fn run(&self, program: &str, args: &[&str]) -> String {
        let out = self.command(program).args(args).output().unwrap_or_else(|e| panic!("{program}: {e}"));
        assert!(out.status.success(), "{program} {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// The folder holding the cluster's state and logs.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    fn diagnose(&self, what: &str) -> String {
        let logs: Vec<String> = ["munged", "slurmctld", "slurmd"]
            .iter()
            .filter_map(|n| std::fs::read_to_string(self.dir().join("log").join(format!("{n}.out"))).ok())
            .map(|t| t.lines().rev().take(3).collect::<Vec<_>>().join(" | "))
            .collect();
        format!("{what}; daemon output: {}", logs.join(" || "))
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        // Jobs first (their slurmstepd processes outlive slurmd), then the daemons in reverse order, by pid.
        let _ = self.command("scancel").args(["--user", "root"]).output();
        let none_left = || {
            let out = self.command("squeue").args(["-h", "-o", "%i"]).output();
            out.is_ok_and(|o| o.status.success() && o.stdout.is_empty())
        };
        let _ = wait_for(Duration::from_secs(15), none_left);
        while let Some((_, mut child)) = self.daemons.pop() {
            // SAFETY: kill(2) on the pid of a child this struct started and has not reaped.
            unsafe {
                libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
            }
            let start = Instant::now();
            while child.try_wait().ok().flatten().is_none() && start.elapsed() < Duration::from_secs(10) {
                std::thread::sleep(Duration::from_millis(100));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The cluster's configuration: one node with 2 CPUs and most of this machine's memory, partition `debug`.
fn slurm_conf(root: &Path, socket: &Path) -> Result<String, String> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").map_err(|e| e.to_string())?;
    let kib: u64 = meminfo
        .lines()
        .find_map(|l| l.strip_prefix("MemTotal:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .ok_or("no MemTotal in /proc/meminfo")?;
    let (ctld_port, slurmd_port) = (free_port()?, free_port()?);
    let r = root.display();
    Ok(format!(
        "ClusterName=avatarback-test
SlurmctldHost=localhost
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={socket},cred_expire=5
CredType=cred/munge
StateSaveLocation={r}/state
SlurmdSpoolDir={r}/spool
SlurmctldPidFile={r}/slurmctld.pid
SlurmdPidFile={r}/slurmd.pid
SlurmctldLogFile={r}/log/slurmctld.log
SlurmdLogFile={r}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
KillWait=2
SlurmdParameters=config_overrides
NodeName=localhost NodeAddr=127.0.0.1 CPUs=2 RealMemory={mem} State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
",
        socket = socket.display(),
        mem = kib / 1024 * 3 / 4,
    ))
}

fn free_port() -> Result<u16, String> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").map_err(|e| e.to_string())?;
    listener.local_addr().map(|a| a.port()).map_err(|e| e.to_string())
}

fn random_bytes(n: usize) -> Result<Vec<u8>, String> {
    use std::io::Read;
    let mut buf = vec![0u8; n];
    std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut buf)).map_err(|e| e.to_string())?;
    Ok(buf)
}

fn set_mode(path: &Path, mode: u32) -> Result<(), String> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).map_err(|e| e.to_string())
}

/// `name` on PATH or in the sbin folders (daemons live there and root's PATH may lack them).
fn find_program(name: &str) -> Result<PathBuf, String> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/sbin", "/usr/bin", "/sbin"].map(PathBuf::from))
        .map(|d| d.join(name))
        .find(|p| p.is_file())
        .ok_or_else(|| format!("{name} not found (apt-get install slurm-wlm munge)"))
}

/// Polls `done` every 100 ms until it holds or `limit` passes.
pub fn wait_for(limit: Duration, mut done: impl FnMut() -> bool) -> Result<(), ()> {
    let start = Instant::now();
    while start.elapsed() < limit {
        if done() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if done() {
        Ok(())
    } else {
        Err(())
    }
}
