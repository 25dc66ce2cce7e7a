//! Worker identities (`host:pid:n`) and which of them are dead on this machine.

use super::*;

/// A worker process's identity in the store: `w-<host>-<pid>-<random>` (the host and process
/// let [`dead_local_workers`] end the leases of a crashed process of this machine at once).
pub fn new_worker_id() -> String {
    let id = new_id("w");
    let random = id.rsplit('-').next().unwrap_or("0");
    format!("w-{}-{}-{random}", hostname(), std::process::id())
}

pub(super) fn hostname() -> String {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .unwrap_or_default();
    let name: String = name
        .trim()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if name.is_empty() { "host".into() } else { name }
}

/// Whether process `pid` of this machine exists (`kill(pid, 0)`); `true` where that cannot be
/// asked, so that only the lease decides.
pub(super) fn process_alive(pid: u32) -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            return true;
        };
        // SAFETY: signal 0 performs the permission and existence checks only.
        let r = unsafe { libc::kill(pid, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        let _ = pid;
        true
    }
}

/// The lease holders among `holders` that are processes of this machine that no longer exist
/// (their leases can end now rather than when they expire). A reused process id keeps a dead
/// worker's lease until it expires, never the reverse.
pub fn dead_local_workers(holders: &[String]) -> Vec<String> {
    let host = hostname();
    holders
        .iter()
        .filter(|w| {
            let mut parts = w.rsplitn(3, '-');
            let (_random, pid, rest) = (parts.next(), parts.next(), parts.next());
            let same_host = rest.is_some_and(|r| r.strip_prefix("w-") == Some(host.as_str()));
            let pid = pid.and_then(|p| p.parse::<u32>().ok());
            same_host && pid.is_some_and(|p| p != std::process::id() && !process_alive(p))
        })
        .cloned()
        .collect()
}
