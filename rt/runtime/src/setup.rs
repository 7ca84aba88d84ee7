//! Real-time setup of the calling thread: core pinning, `SCHED_FIFO`, `mlockall`.
//!
//! A lab machine rarely grants all three at first. A controller that refused to start without
//! them would be useless for development, and one that silently ran without them would report
//! latency tails nobody can explain. So [`apply`] asks for each item separately and records
//! what the OS answered in an [`RtGrant`]: granted, not requested, or refused with the reason
//! and the concrete line that grants it (limits.conf, `setcap`, `ulimit`). Only a request that
//! can never succeed on this machine (a core id that does not exist, a priority outside the
//! `SCHED_FIFO` range) is an error: that is a configuration mistake, not a permission.
//!
//! Everything here is set-up code: it allocates, reads `/proc` and makes system calls freely.
//! Call it once at the start of the real-time thread, before its loop.

use std::fmt;
use std::hint::black_box;

use serde::{Deserialize, Serialize};

/// `CAP_IPC_LOCK` bit in the capability sets (linux/capability.h).
const CAP_IPC_LOCK: u32 = 14;
/// `CAP_SYS_NICE` bit in the capability sets (linux/capability.h).
const CAP_SYS_NICE: u32 = 23;
/// The rtprio ceiling the grant lines suggest when the request is below it: it leaves
/// priorities 91..=99 to the kernel's own real-time threads (watchdogs, migration).
const SUGGESTED_RTPRIO: i32 = 90;

/// What the real-time thread asks the OS for. Each item is optional; `Default` asks for nothing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtRequest {
    /// Pin the thread to this core id (as `core_affinity` and `taskset` number them).
    pub core: Option<usize>,
    /// Run under `SCHED_FIFO` at this priority, 1..=99 on Linux (higher preempts lower).
    pub priority: Option<i32>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page of the process is ever paged out or
    /// faulted in lazily again. Process-wide, not per thread.
    pub lock_memory: bool,
}

/// What the OS answered for one item of an [`RtRequest`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum GrantStatus {
    /// The item is in effect.
    Granted,
    /// The request did not ask for it.
    NotRequested,
    /// The OS said no; the thread runs without it.
    Refused {
        /// The error and its likely cause, e.g. `EPERM: RLIMIT_RTPRIO is 0 ...`.
        why: String,
        /// Concrete ways to grant it, e.g. a limits.conf line or a `setcap` command.
        how_to_grant: String,
    },
}

impl GrantStatus {
    /// True for [`GrantStatus::Refused`].
    pub fn is_refused(&self) -> bool {
        matches!(self, GrantStatus::Refused { .. })
    }
}

/// Real-time throttling of the kernel (`/proc/sys/kernel/sched_rt_runtime_us` not -1):
/// all real-time threads together may run `runtime_us` of every `period_us`; a thread that
/// never sleeps is paused for the rest of the period. Informational: a loop that sleeps every
/// tick never meets it, a busy-spinning one can.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtThrottle {
    /// `kernel.sched_rt_runtime_us`.
    pub runtime_us: i64,
    /// `kernel.sched_rt_period_us`.
    pub period_us: i64,
}

/// What [`apply`] obtained, item by item. Printed at start-up (Display) and stored with a
/// run's latency report (Serialize), so a latency tail can be read next to its conditions.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtGrant {
    /// What was asked.
    pub request: RtRequest,
    /// Core pinning.
    pub core: GrantStatus,
    /// `SCHED_FIFO` at the requested priority.
    pub priority: GrantStatus,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub lock_memory: GrantStatus,
    /// Kernel RT throttling, recorded when `SCHED_FIFO` was granted and throttling is on.
    pub rt_throttle: Option<RtThrottle>,
}

impl RtGrant {
    /// One line per refused item: what was refused, why, and how to grant it.
    pub fn warnings(&self) -> Vec<String> {
        self.lines()
            .into_iter()
            .filter(|(_, outcome)| outcome.is_refused())
            .map(|(item, outcome)| format!("{item}: {}", describe(outcome, "")))
            .collect()
    }

    /// True when every requested item was granted.
    pub fn all_granted(&self) -> bool {
        !self.core.is_refused() && !self.priority.is_refused() && !self.lock_memory.is_refused()
    }

    /// (item label, outcome) in the order they are applied.
    fn lines(&self) -> [(String, &GrantStatus); 3] {
        let core = match self.request.core {
            Some(id) => format!("core {id}"),
            None => "core".to_string(),
        };
        let priority = match self.request.priority {
            Some(p) => format!("SCHED_FIFO {p}"),
            None => "scheduling".to_string(),
        };
        [
            (core, &self.core),
            ("mlockall".to_string(), &self.lock_memory),
            (priority, &self.priority),
        ]
    }
}

/// `granted_text` names what a granted item means ("pinned", "locked", ...).
fn describe(outcome: &GrantStatus, granted_text: &str) -> String {
    match outcome {
        GrantStatus::Granted => granted_text.to_string(),
        GrantStatus::NotRequested => "not requested".to_string(),
        GrantStatus::Refused { why, how_to_grant } => {
            format!("refused ({why}) — grant with {how_to_grant}")
        }
    }
}

impl fmt::Display for RtGrant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let granted = ["pinned", "locked (current and future pages)", "granted"];
        for ((item, outcome), granted_text) in self.lines().iter().zip(granted) {
            let text = match (outcome, item.as_str()) {
                (GrantStatus::NotRequested, "core") => "not pinned (not requested)".to_string(),
                (GrantStatus::NotRequested, "scheduling") => {
                    "SCHED_OTHER (no priority requested)".to_string()
                }
                (GrantStatus::NotRequested, "mlockall") => "not locked (not requested)".to_string(),
                _ => describe(outcome, granted_text),
            };
            writeln!(f, "{item}: {text}")?;
        }
        if let Some(t) = self.rt_throttle {
            writeln!(
                f,
                "note: RT throttling is on: real-time threads may run {} us of every {} us \
                 (kernel.sched_rt_runtime_us); a thread that never sleeps is paused for the rest \
                 of each period (`sysctl kernel.sched_rt_runtime_us=-1` lifts it on a dedicated \
                 machine)",
                t.runtime_us, t.period_us
            )?;
        }
        Ok(())
    }
}

/// A request that cannot succeed on this machine whatever the permissions.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The core id is not an online CPU.
    #[error(
        "core {requested} is not an online CPU of this machine; online core ids: {}",
        list(available)
    )]
    NoSuchCore {
        /// The id asked for.
        requested: usize,
        /// The machine's online CPUs.
        available: Vec<usize>,
    },
    /// The list of cores could not be read.
    #[error("cannot list this machine's CPUs (/sys/devices/system/cpu/online, sched_getaffinity)")]
    NoCoreList,
    /// The priority is outside what `SCHED_FIFO` accepts.
    #[error("SCHED_FIFO priority {requested} is outside {min}..={max}")]
    PriorityOutOfRange {
        /// The priority asked for.
        requested: i32,
        /// `sched_get_priority_min(SCHED_FIFO)`.
        min: i32,
        /// `sched_get_priority_max(SCHED_FIFO)`.
        max: i32,
    },
    /// A thread of this crate could not be started.
    #[error("cannot start thread `{name}`: {source}")]
    Spawn {
        /// The thread's name.
        name: &'static str,
        /// What `std::thread::Builder::spawn` said.
        source: std::io::Error,
    },
}

fn list(ids: &[usize]) -> String {
    ids.iter()
        .map(|id| id.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

impl RtRequest {
    /// Checks what no permission can fix: the core id is an online CPU of the machine and
    /// the priority is in the `SCHED_FIFO` range.
    ///
    /// Online, not merely in this thread's affinity mask: a core isolated with `isolcpus=` is
    /// in no process's default mask, and it is exactly the core a lab dedicates to the loop
    /// (pinning to it works; a cpuset that forbids it is reported by [`apply`] as refused).
    pub fn validate(&self) -> Result<(), SetupError> {
        if let Some(requested) = self.core {
            let available = online_cpus().ok_or(SetupError::NoCoreList)?;
            if !available.contains(&requested) {
                return Err(SetupError::NoSuchCore {
                    requested,
                    available,
                });
            }
        }
        if let Some(requested) = self.priority {
            // SAFETY: plain queries without pointers; they cannot fail for SCHED_FIFO.
            let (min, max) = unsafe {
                (
                    libc::sched_get_priority_min(libc::SCHED_FIFO),
                    libc::sched_get_priority_max(libc::SCHED_FIFO),
                )
            };
            if !(min..=max).contains(&requested) {
                return Err(SetupError::PriorityOutOfRange {
                    requested,
                    min,
                    max,
                });
            }
        }
        Ok(())
    }
}

/// Applies `request` to the calling thread and reports what was granted.
///
/// Order: pin first (so that what follows, including the pages `mlockall` faults in, happens
/// on the chosen core), then lock memory (faulting in every page takes a while and should not
/// happen at real-time priority, where it would hold the core), then `SCHED_FIFO` last.
///
/// Refusals by the OS are not errors: they are recorded in the [`RtGrant`], whose
/// [`RtGrant::warnings`] the caller should print. Memory locking is process-wide: it also
/// covers every other thread, and stays after this thread ends.
///
/// # Errors
/// [`SetupError::NoSuchCore`] (the message lists the valid ids), [`SetupError::NoCoreList`],
/// [`SetupError::PriorityOutOfRange`]: see [`RtRequest::validate`].
pub fn apply(request: &RtRequest) -> Result<RtGrant, SetupError> {
    request.validate()?;
    Ok(apply_validated(request))
}

/// [`apply`] after [`RtRequest::validate`]; a pinning failure here (the mask changed since)
/// is recorded as refused.
pub(crate) fn apply_validated(request: &RtRequest) -> RtGrant {
    let core = match request.core {
        None => GrantStatus::NotRequested,
        Some(id) => pin(id),
    };
    let lock_memory = if request.lock_memory {
        lock_all_memory()
    } else {
        GrantStatus::NotRequested
    };
    let (priority, rt_throttle) = match request.priority {
        None => (GrantStatus::NotRequested, None),
        Some(p) => {
            let outcome = set_fifo(p);
            // Throttling only concerns a thread that does run at real-time priority.
            let throttle = (outcome == GrantStatus::Granted)
                .then(read_rt_throttle)
                .flatten();
            (outcome, throttle)
        }
    };
    RtGrant {
        request: *request,
        core,
        priority,
        lock_memory,
        rt_throttle,
    }
}

/// The machine's online CPUs, from `/sys/devices/system/cpu/online` (`0-3`, `0,2-5`); falls
/// back to this thread's affinity mask where that file is missing.
fn online_cpus() -> Option<Vec<usize>> {
    match std::fs::read_to_string("/sys/devices/system/cpu/online") {
        Ok(text) => parse_cpu_list(text.trim()),
        Err(_) => core_affinity::get_core_ids().map(|ids| ids.into_iter().map(|c| c.id).collect()),
    }
}

/// Parses the kernel's CPU list format: comma-separated ids and `a-b` ranges.
fn parse_cpu_list(text: &str) -> Option<Vec<usize>> {
    let mut ids = Vec::new();
    for part in text.split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => ids.extend(a.trim().parse::<usize>().ok()?..=b.trim().parse().ok()?),
            None => ids.push(part.trim().parse().ok()?),
        }
    }
    Some(ids)
}

/// Restricts the calling thread (and every thread it spawns afterwards) to the online CPUs
/// other than `core`, so that the control loop's core is left to the control thread: what
/// `isolcpus=` does for a whole machine, done for one process. Returns whether the mask was
/// set (false on a one-core machine, an unknown core, or a refusal).
pub fn keep_off_core(core: usize) -> bool {
    let Some(online) = online_cpus() else {
        return false;
    };
    if !online.contains(&core) || online.len() < 2 {
        return false;
    }
    let others: Vec<usize> = online.into_iter().filter(|&c| c != core).collect();
    // SAFETY: `set` is a plain bitmask on the stack, filled with CPU_SET for ids below
    // CPU_SETSIZE and passed with its size; pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in others.iter().filter(|&&c| c < libc::CPU_SETSIZE as usize) {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

fn pin(id: usize) -> GrantStatus {
    if core_affinity::set_for_current(core_affinity::CoreId { id }) {
        GrantStatus::Granted
    } else {
        let err = std::io::Error::last_os_error();
        GrantStatus::Refused {
            why: format!("sched_setaffinity: {err}"),
            how_to_grant: "check that the core is in the process's cpuset (`taskset -p $$`, \
                           `cat /sys/fs/cgroup/cpuset.cpus.effective`) and not taken offline"
                .to_string(),
        }
    }
}

fn lock_all_memory() -> GrantStatus {
    // SAFETY: mlockall takes only flags and touches no memory of ours.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        return GrantStatus::Granted;
    }
    let errno = std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
    memlock_refusal(
        errno,
        &Privileges {
            limit: rlimit(libc::RLIMIT_MEMLOCK),
            capable: has_capability(CAP_IPC_LOCK),
            exe: exe_path(),
        },
    )
}

fn set_fifo(priority: i32) -> GrantStatus {
    // SAFETY: sched_param is a plain C struct of integers; all-zero is a valid value.
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    param.sched_priority = priority;
    // SAFETY: pthread_self() is the calling thread, alive for the call; `param` is valid for
    // reads during it.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        return GrantStatus::Granted;
    }
    fifo_refusal(
        rc,
        priority,
        &Privileges {
            limit: rlimit(libc::RLIMIT_RTPRIO),
            capable: has_capability(CAP_SYS_NICE),
            exe: exe_path(),
        },
    )
}

/// What explains a refusal, read from the process when it happens (and given directly by the
/// tests, which cannot make a root process be refused).
struct Privileges {
    /// The soft rlimit concerned (RLIMIT_MEMLOCK bytes or RLIMIT_RTPRIO), if readable.
    limit: Option<libc::rlim_t>,
    /// Whether the capability concerned (CAP_IPC_LOCK or CAP_SYS_NICE) is effective.
    capable: bool,
    /// The executable, for the `setcap` line.
    exe: String,
}

fn limit_text(limit: Option<libc::rlim_t>, unit: &str) -> String {
    match limit {
        Some(libc::RLIM_INFINITY) => "unlimited".to_string(),
        Some(n) => format!("{n}{unit}"),
        None => "unknown".to_string(),
    }
}

/// The refusal of `mlockall` with `errno`.
fn memlock_refusal(errno: i32, p: &Privileges) -> GrantStatus {
    let limit = limit_text(p.limit, " bytes");
    let usual = format!(
        "/etc/security/limits.conf: `@realtime - memlock unlimited` (user in group realtime, \
         log in again); or `ulimit -l unlimited` in the shell that starts it (past the hard \
         limit only as root); or `sudo setcap cap_sys_nice,cap_ipc_lock+ep {}`",
        p.exe
    );
    let (why, how_to_grant) = match errno {
        libc::ENOMEM if p.capable => (
            "ENOMEM although CAP_IPC_LOCK is present: not enough free memory to lock the \
             whole process"
                .to_string(),
            "free memory on the machine, or map less (smaller buffers, fewer threads)".to_string(),
        ),
        libc::ENOMEM => (
            format!(
                "ENOMEM: RLIMIT_MEMLOCK ({limit}) is smaller than the process's memory and it \
                 lacks CAP_IPC_LOCK"
            ),
            usual,
        ),
        libc::EPERM => (
            format!("EPERM: RLIMIT_MEMLOCK is {limit} and the process lacks CAP_IPC_LOCK"),
            usual,
        ),
        _ => (std::io::Error::from_raw_os_error(errno).to_string(), usual),
    };
    GrantStatus::Refused { why, how_to_grant }
}

/// The refusal of `SCHED_FIFO` at `priority` with error code `errno`.
fn fifo_refusal(errno: i32, priority: i32, p: &Privileges) -> GrantStatus {
    let ceiling = priority.max(SUGGESTED_RTPRIO);
    let rlimit_allows = matches!(p.limit,
        Some(r) if r == libc::RLIM_INFINITY || r >= libc::rlim_t::try_from(priority).unwrap_or(0));
    let rtprio = limit_text(p.limit, "");
    let usual = format!(
        "/etc/security/limits.conf: `@realtime - rtprio {ceiling}` (user in group realtime, \
         log in again); or `ulimit -r {ceiling}` in the shell that starts it (past the hard \
         limit only as root); or `sudo setcap cap_sys_nice,cap_ipc_lock+ep {}`",
        p.exe
    );
    let (why, how_to_grant) = match errno {
        libc::EPERM if !p.capable && !rlimit_allows => (
            format!(
                "EPERM: RLIMIT_RTPRIO is {rtprio} (< {priority}) and the process lacks \
                 CAP_SYS_NICE"
            ),
            usual,
        ),
        libc::EPERM => (
            format!(
                "EPERM although {} allows it: the cgroup has no real-time budget (RT group \
                 scheduling) or a container forbids it",
                if p.capable {
                    "CAP_SYS_NICE".to_string()
                } else {
                    format!("RLIMIT_RTPRIO {rtprio}")
                }
            ),
            "give the cgroup real-time time (cgroup v1: `echo 950000 > \
             /sys/fs/cgroup/cpu/<group>/cpu.rt_runtime_us`), or in docker \
             `--cap-add=SYS_NICE --ulimit rtprio=99` (and `--cpu-rt-runtime=950000` where RT \
             group scheduling is on)"
                .to_string(),
        ),
        _ => (std::io::Error::from_raw_os_error(errno).to_string(), usual),
    };
    GrantStatus::Refused { why, how_to_grant }
}

/// The type of getrlimit's first argument differs between C libraries.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
type Resource = libc::__rlimit_resource_t;
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
type Resource = libc::c_int;

/// The soft limit of `resource`, or None if it cannot be read.
fn rlimit(resource: Resource) -> Option<libc::rlim_t> {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `lim` is a valid, writable rlimit for the duration of the call.
    let rc = unsafe { libc::getrlimit(resource, &mut lim) };
    (rc == 0).then_some(lim.rlim_cur)
}

/// Whether the calling thread's effective capability set holds `bit`.
fn has_capability(bit: u32) -> bool {
    let status = std::fs::read_to_string("/proc/thread-self/status")
        .or_else(|_| std::fs::read_to_string("/proc/self/status"))
        .unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .is_some_and(|caps| caps & (1u64 << bit) != 0)
}

/// The running executable, for a `setcap` line that can be pasted as is.
fn exe_path() -> String {
    std::env::current_exe()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| "target/release/robocap".to_string())
}

fn read_rt_throttle() -> Option<RtThrottle> {
    let read = |name: &str| -> Option<i64> {
        std::fs::read_to_string(format!("/proc/sys/kernel/{name}"))
            .ok()?
            .trim()
            .parse()
            .ok()
    };
    let runtime_us = read("sched_rt_runtime_us")?;
    if runtime_us < 0 {
        return None;
    }
    Some(RtThrottle {
        runtime_us,
        period_us: read("sched_rt_period_us").unwrap_or(1_000_000),
    })
}

/// Page size assumed when touching the stack; a smaller real page only means more touches.
const STACK_CHUNK: usize = 4096;

/// Touches `bytes` of the calling thread's stack below the current frame, so that the loop's
/// later stack growth finds the pages already mapped and, after `mlockall(MCL_FUTURE)`, locked:
/// no page fault (a trip into the kernel of microseconds) on the first deep call of a tick.
///
/// Keep `bytes` well below the thread's stack size minus what is already in use (threads
/// spawned by std get 2 MiB by default, the main thread usually 8 MiB): touching past the end
/// of the stack hits the guard page and aborts the process. 64-256 KiB covers a control tick.
pub fn prefault_stack(bytes: usize) {
    touch_stack(bytes.div_ceil(STACK_CHUNK));
}

/// One stack frame holding one chunk per level; recursion rather than one big array because
/// Rust has no dynamically sized stack arrays.
#[inline(never)]
fn touch_stack(chunks: usize) {
    if chunks == 0 {
        return;
    }
    let mut chunk = [0u8; STACK_CHUNK];
    // black_box makes the zeroing observable, so the writes (the page touches) are not
    // optimized away.
    black_box(&mut chunk);
    touch_stack(chunks - 1);
    // Using the chunk after the call keeps this frame alive during it (no tail call), so the
    // frames stack up instead of reusing one.
    black_box(&chunk);
}

/// SCHED_FIFO priority of the threads that feed the control thread (serial readers, the arm
/// link): below the control thread's default of 80, above every ordinary thread, so that a
/// loaded host starves them last.
pub const IO_PRIORITY: i32 = 60;

/// Asks for `SCHED_FIFO` at `priority` (clamped to 1..=99) for the calling thread, without
/// pinning or locking memory, and says what the OS answered; a refusal leaves the thread as
/// it was.
pub fn request_priority(priority: i32) -> RtGrant {
    apply_validated(&RtRequest {
        core: None,
        priority: Some(priority.clamp(1, 99)),
        lock_memory: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeping_off_a_core_leaves_it_out_of_the_mask_of_later_threads() {
        let online = online_cpus().unwrap();
        if online.len() < 2 {
            return;
        }
        let core = *online.last().unwrap();
        std::thread::spawn(move || {
            assert!(keep_off_core(core));
            let child = std::thread::spawn(|| {
                core_affinity::get_core_ids()
                    .unwrap()
                    .into_iter()
                    .map(|c| c.id)
                    .collect::<Vec<_>>()
            })
            .join()
            .unwrap();
            assert!(!child.contains(&core), "{child:?}");
            assert!(!child.is_empty());
        })
        .join()
        .unwrap();
        assert!(!keep_off_core(usize::MAX), "a core that is not online");
    }

    #[test]
    fn the_kernels_cpu_lists_parse() {
        assert_eq!(parse_cpu_list("0-3"), Some(vec![0, 1, 2, 3]));
        assert_eq!(parse_cpu_list("0,2-4,7"), Some(vec![0, 2, 3, 4, 7]));
        assert_eq!(parse_cpu_list("0"), Some(vec![0]));
        assert_eq!(parse_cpu_list("x"), None);
    }

    #[test]
    fn an_online_core_outside_the_affinity_mask_is_accepted() {
        // As under isolcpus: this thread may not run on the last core, yet pinning to it is
        // a valid request.
        let online = online_cpus().unwrap();
        let last = *online.last().unwrap();
        if online.len() < 2 {
            return;
        }
        std::thread::spawn(move || {
            assert!(core_affinity::set_for_current(core_affinity::CoreId {
                id: 0
            }));
            let req = RtRequest {
                core: Some(last),
                priority: None,
                lock_memory: false,
            };
            req.validate().unwrap();
            let grant = apply(&req).unwrap();
            assert_eq!(grant.core, GrantStatus::Granted);
        })
        .join()
        .unwrap();
    }

    fn refused_grant() -> RtGrant {
        RtGrant {
            request: RtRequest {
                core: Some(1),
                priority: Some(80),
                lock_memory: true,
            },
            core: GrantStatus::Granted,
            priority: GrantStatus::Refused {
                why: "EPERM: RLIMIT_RTPRIO is 0 (< 80) and the process lacks CAP_SYS_NICE"
                    .to_string(),
                how_to_grant: "/etc/security/limits.conf: `@realtime - rtprio 90`".to_string(),
            },
            lock_memory: GrantStatus::Refused {
                why: "EPERM: RLIMIT_MEMLOCK is 0 bytes".to_string(),
                how_to_grant: "/etc/security/limits.conf: `@realtime - memlock unlimited`"
                    .to_string(),
            },
            rt_throttle: Some(RtThrottle {
                runtime_us: 950_000,
                period_us: 1_000_000,
            }),
        }
    }

    #[test]
    fn display_of_a_refused_grant_names_the_way_to_grant_it() {
        let text = refused_grant().to_string();
        assert!(text.contains("core 1: pinned"), "{text}");
        assert!(
            text.contains("SCHED_FIFO 80: refused (EPERM: RLIMIT_RTPRIO is 0"),
            "{text}"
        );
        assert!(text.contains("@realtime - rtprio 90"), "{text}");
        assert!(text.contains("@realtime - memlock unlimited"), "{text}");
        assert!(text.contains("sched_rt_runtime_us"), "{text}");
        assert_eq!(text.lines().count(), 4, "{text}");
    }

    #[test]
    fn warnings_list_exactly_the_refused_items() {
        let g = refused_grant();
        let w = g.warnings();
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(w[0].starts_with("mlockall: refused"), "{w:?}");
        assert!(w[1].starts_with("SCHED_FIFO 80: refused"), "{w:?}");
        assert!(w[1].contains("rtprio 90"), "{w:?}");
        assert!(!g.all_granted());
    }

    #[test]
    fn a_grant_serializes_with_tagged_outcomes() {
        let json = serde_json::to_value(refused_grant()).unwrap();
        assert_eq!(json["core"]["status"], "granted");
        assert_eq!(json["priority"]["status"], "refused");
        assert!(json["priority"]["how_to_grant"]
            .as_str()
            .unwrap()
            .contains("rtprio"));
        assert_eq!(json["request"]["priority"], 80);
        let back: RtGrant = serde_json::from_value(json).unwrap();
        assert_eq!(back, refused_grant());
    }

    fn privileges(limit: Option<libc::rlim_t>, capable: bool) -> Privileges {
        Privileges {
            limit,
            capable,
            exe: "target/release/robocap".to_string(),
        }
    }

    fn refusal(outcome: GrantStatus) -> (String, String) {
        match outcome {
            GrantStatus::Refused { why, how_to_grant } => (why, how_to_grant),
            other => panic!("expected a refusal, got {other:?}"),
        }
    }

    #[test]
    fn fifo_refused_for_lack_of_rtprio_names_limits_conf_ulimit_and_setcap() {
        let (why, how) = refusal(fifo_refusal(libc::EPERM, 80, &privileges(Some(0), false)));
        assert_eq!(
            why,
            "EPERM: RLIMIT_RTPRIO is 0 (< 80) and the process lacks CAP_SYS_NICE"
        );
        assert!(
            how.contains("/etc/security/limits.conf: `@realtime - rtprio 90`"),
            "{how}"
        );
        assert!(how.contains("`ulimit -r 90`"), "{how}");
        assert!(
            how.contains("`sudo setcap cap_sys_nice,cap_ipc_lock+ep target/release/robocap`"),
            "{how}"
        );
        assert!(!how.contains('\n') && !how.contains("  "), "{how}");
        // A request above the usual ceiling asks for a ceiling that covers it.
        let (_, how) = refusal(fifo_refusal(libc::EPERM, 95, &privileges(Some(50), false)));
        assert!(
            how.contains("rtprio 95") && how.contains("ulimit -r 95"),
            "{how}"
        );
    }

    #[test]
    fn fifo_refused_despite_the_privilege_points_at_cgroups_and_containers() {
        for p in [
            privileges(Some(0), true),
            privileges(Some(libc::RLIM_INFINITY), false),
        ] {
            let (why, how) = refusal(fifo_refusal(libc::EPERM, 80, &p));
            assert!(why.starts_with("EPERM although"), "{why}");
            assert!(how.contains("cpu.rt_runtime_us"), "{how}");
            assert!(how.contains("--cap-add=SYS_NICE"), "{how}");
        }
    }

    #[test]
    fn memlock_refusals_name_the_limit_and_the_remedy() {
        let (why, how) = refusal(memlock_refusal(
            libc::ENOMEM,
            &privileges(Some(65536), false),
        ));
        assert!(
            why.starts_with("ENOMEM: RLIMIT_MEMLOCK (65536 bytes)"),
            "{why}"
        );
        assert!(how.contains("`@realtime - memlock unlimited`"), "{how}");
        assert!(how.contains("`ulimit -l unlimited`"), "{how}");
        assert!(
            how.contains("cap_ipc_lock+ep target/release/robocap"),
            "{how}"
        );
        assert!(!how.contains('\n') && !how.contains("  "), "{how}");

        let (why, _) = refusal(memlock_refusal(libc::EPERM, &privileges(Some(0), false)));
        assert_eq!(
            why,
            "EPERM: RLIMIT_MEMLOCK is 0 bytes and the process lacks CAP_IPC_LOCK"
        );
        let (why, how) = refusal(memlock_refusal(libc::ENOMEM, &privileges(None, true)));
        assert!(why.contains("CAP_IPC_LOCK is present"), "{why}");
        assert!(how.contains("free memory"), "{how}");
    }

    #[test]
    fn an_empty_request_grants_nothing_and_warns_of_nothing() {
        let g = apply(&RtRequest::default()).unwrap();
        assert_eq!(g.core, GrantStatus::NotRequested);
        assert_eq!(g.priority, GrantStatus::NotRequested);
        assert_eq!(g.lock_memory, GrantStatus::NotRequested);
        assert!(g.warnings().is_empty());
        assert!(g.all_granted());
        let text = g.to_string();
        assert!(text.contains("core: not pinned (not requested)"), "{text}");
        assert!(text.contains("scheduling: SCHED_OTHER"), "{text}");
    }

    #[test]
    fn a_core_that_does_not_exist_is_an_error_listing_the_valid_ids() {
        let err = apply(&RtRequest {
            core: Some(9999),
            ..RtRequest::default()
        })
        .unwrap_err();
        let SetupError::NoSuchCore {
            requested,
            ref available,
        } = err
        else {
            panic!("expected NoSuchCore, got {err}");
        };
        assert_eq!(requested, 9999);
        assert!(!available.is_empty());
        let msg = err.to_string();
        assert!(msg.contains("9999"), "{msg}");
        for id in available {
            assert!(msg.contains(&id.to_string()), "{msg}");
        }
    }

    #[test]
    fn a_priority_outside_the_fifo_range_is_an_error() {
        for p in [0, 100, -3] {
            let err = RtRequest {
                priority: Some(p),
                ..RtRequest::default()
            }
            .validate()
            .unwrap_err();
            assert!(
                matches!(err, SetupError::PriorityOutOfRange { requested, .. } if requested == p),
                "{err}"
            );
        }
    }

    #[test]
    fn prefaulting_the_stack_leaves_nothing_to_fault_the_second_time() {
        // On a fresh thread so the test's own stack use does not matter.
        let faults = std::thread::spawn(|| {
            let minflt = || {
                // SAFETY: rusage is plain integers, all-zero valid; `ru` is writable.
                let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
                // SAFETY: RUSAGE_THREAD with a valid, writable rusage.
                unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
                ru.ru_minflt
            };
            prefault_stack(256 * 1024);
            let before = minflt();
            prefault_stack(256 * 1024);
            minflt() - before
        })
        .join()
        .unwrap();
        // 64 pages would fault without the first pass; allow a few for unrelated faults.
        assert!(
            faults < 16,
            "{faults} minor faults on an already touched stack"
        );
    }
}
