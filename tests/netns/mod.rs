//! Two "hosts" on one machine for the tests of actors across hosts: network namespaces
//! joined by a veth pair (addresses 10.213.N.1 and .2). Each host has its own tmpfs, which
//! every process started in it sees as `/dev/shm` (bound there in the mount namespace
//! `ip netns exec` creates for each process), and its own `TMPDIR` (so iceoryx2's sockets
//! and the user's private directory differ too): no shared memory is shared between hosts.
//! Needs root; [`Hosts::new`] says why when it cannot set them up, and the test then
//! reports itself skipped.

use std::path::{Path, PathBuf};
use std::process::Command;
use system_tests::Proc;

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Mounts a tmpfs (mode 1777, as /dev/shm) on `dir`.
fn mount_tmpfs(dir: &Path) -> Result<(), String> {
    let ok = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "mode=1777", "tmpfs"])
        .arg(dir)
        .status()
        .map_err(|e| format!("mount: {e}"))?
        .success();
    if ok {
        Ok(())
    } else {
        Err(format!("mount -t tmpfs on {} failed", dir.display()))
    }
}

/// One namespace.
pub struct Host {
    pub ns: String,
    pub addr: String,
    pub tmp: PathBuf,
    /// The host's tmpfs, its processes' /dev/shm.
    pub shm: PathBuf,
}

impl Host {
    /// Starts `program args` in this host, with `env` set.
    pub fn spawn(&self, program: &Path, args: &[&str], env: &[(&str, &Path)]) -> Proc {
        let script = "mount --bind \"$G1_SHM\" /dev/shm && exec \"$@\"";
        let mut full: Vec<&str> = vec!["netns", "exec", &self.ns, "sh", "-c", script, "sh"];
        let prog = program.to_str().unwrap();
        full.push(prog);
        full.extend_from_slice(args);
        let mut envs: Vec<(&str, &Path)> = vec![
            ("TMPDIR", self.tmp.as_path()),
            ("G1_SHM", self.shm.as_path()),
        ];
        envs.extend_from_slice(env);
        Proc::spawn_env(Path::new("ip"), &full, &envs)
    }

    /// SIGKILL to every process of this host: the host dies.
    pub fn kill_all(&self) -> usize {
        let out = Command::new("ip")
            .args(["netns", "pids", &self.ns])
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default();
        let pids: Vec<i32> = out
            .split_whitespace()
            .filter_map(|p| p.parse().ok())
            .collect();
        for &p in &pids {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(p),
                nix::sys::signal::Signal::SIGKILL,
            );
        }
        pids.len()
    }

    /// Cuts this host's link (the veth down): a partition.
    pub fn link(&self, up: bool) -> Result<(), String> {
        ip(&[
            "-n",
            &self.ns,
            "link",
            "set",
            "veth0",
            if up { "up" } else { "down" },
        ])
    }
}

/// Two hosts joined by a veth pair.
pub struct Hosts {
    pub learner: Host,
    pub remote: Host,
}

impl Hosts {
    /// Sets up the two namespaces for test `tag`, under `dir`; `Err` with the reason when
    /// this machine cannot (not root, no `ip netns`).
    pub fn new(tag: &str, dir: &Path) -> Result<Self, String> {
        if !nix::unistd::geteuid().is_root() {
            return Err("not root".into());
        }
        let n = std::process::id() % 250 + 1;
        let name = |side: &str| format!("g1{tag}{side}{n}");
        let (a, b) = (name("l"), name("r"));
        let mk = |ns: &str, last: u8| -> Result<Host, String> {
            // short: iceoryx2's socket paths under TMPDIR must fit in 108 bytes
            let tmp = std::env::temp_dir().join(ns);
            let _ = std::fs::remove_dir_all(&tmp);
            let shm = dir.join(format!("{ns}-shm"));
            for d in [&tmp, &shm] {
                std::fs::create_dir_all(d).map_err(|e| e.to_string())?;
            }
            mount_tmpfs(&shm)?;
            Ok(Host {
                ns: ns.to_string(),
                addr: format!("10.213.{n}.{last}"),
                tmp,
                shm,
            })
        };
        let _ = ip(&["netns", "del", &a]);
        let _ = ip(&["netns", "del", &b]);
        let hosts = Hosts {
            learner: mk(&a, 1)?,
            remote: mk(&b, 2)?,
        };
        ip(&["netns", "add", &a])?;
        ip(&["netns", "add", &b])?;
        let (va, vb) = (format!("g1v{tag}{n}a"), format!("g1v{tag}{n}b"));
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        for (h, v) in [(&hosts.learner, &va), (&hosts.remote, &vb)] {
            ip(&["link", "set", v, "netns", &h.ns])?;
            ip(&["-n", &h.ns, "link", "set", v, "name", "veth0"])?;
            ip(&[
                "-n",
                &h.ns,
                "addr",
                "add",
                &format!("{}/24", h.addr),
                "dev",
                "veth0",
            ])?;
            ip(&["-n", &h.ns, "link", "set", "veth0", "up"])?;
            ip(&["-n", &h.ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for h in [&self.learner, &self.remote] {
            h.kill_all();
            let _ = ip(&["netns", "del", &h.ns]);
            let _ = Command::new("umount").arg("-l").arg(&h.shm).status();
            let _ = std::fs::remove_dir_all(&h.tmp);
        }
    }
}

/// Reports a test skipped, loudly, with the reason.
pub fn skip(test: &str, why: &str) {
    eprintln!(
        "SKIPPED {test}: cannot set up network namespaces ({why}); run it as root with iproute2"
    );
    println!("SKIPPED {test}: {why}");
}
