//! The virtual rig: one simulated world ([`crate::sim::World`]) running in real time behind the
//! same interfaces as the lab's hardware, so the controller's real serial and TCP code can be
//! tested end to end without an arm.
//!
//! ```text
//!              ┌──────────── world thread (1 ms steps, absolute deadlines) ───────────┐
//!              │  World::step · ArmModel::step → set_wrist_velocity / gripper target  │
//!              └───┬──────────── 100 Hz counts ──────────┬───────── 10 Hz grams ──────┘
//!                  ▼                                     ▼
//!   Teensy 0/1 threads: TeensyDevice → Link chain → pty    scale thread → Link chain → pty
//!   (17-byte frames, own micros())  /tmp/robocap-rig/teensy0   (`grams:` lines)  .../scale
//!
//!   TCP 502 (command): frames → Request → ArmModel → Reply → Delay/Cutoff → socket
//!   TCP 30003 (report): every 10 ms a real report (state, mode, joint angles) → socket
//! ```
//!
//! * Every wire format comes from [`crate::proto`]; the rig adds no encoder of its own.
//! * Every device writes through the [`link::Link`] trait; faults are decorators over it
//!   ([`link`]), each seeded from [`RigConfig::seed`], so a fault schedule is reproducible:
//!   `Tracer → GarbageBursts → ByteFaults → Stall → Vanishing → pty` for a Teensy,
//!   `Tracer → ByteFaults → Batch → Vanishing → pty` for the scale.
//! * The world is stepped by one thread on absolute 1 ms deadlines (`clock_nanosleep`
//!   `TIMER_ABSTIME`); it catches up in bursts when it was late, so world time tracks the wall
//!   clock. The devices run on their own threads, fed by bounded channels.
//! * Ports 0 pick free ports, and the symlinks go to a private folder unless
//!   [`RigConfig::link_dir`] says where, so tests can run rigs in parallel.
//!
//! [`Rig::start`] returns a [`RigHandle`]: the device paths and addresses, the world's ground
//! truth ([`RigHandle::truth`]), what every link did ([`RigHandle::link_stats`]) and
//! [`RigHandle::stop`]. `robocap rig` runs one from the command line; docs/rig.md explains
//! what each device speaks and every fault.

pub mod arm;
pub mod clock;
pub mod config;
mod engine;
pub mod link;
pub mod plant;
pub mod pour_setup;
pub mod pty;
pub mod scale;
pub mod teensy;
mod xarm_server;

use std::io;
use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;

use crate::rng::Rng;
use crate::sim::{Container, Substance, World, WorldConfig};

pub use config::{
    ArmFaults, ConfigError, ElectrodeFaults, Faults, GarbageMode, RigConfig, ScaleFaults,
    SerialFaults, Window, WorldSettings,
};
pub use link::{LinkCounts, LinkStats};
pub use pour_setup::{virtual_rig_setup, VIRTUAL_RIG_CALIBRATION, VIRTUAL_RIG_MODEL};

use arm::ArmModel;
use clock::RigClock;
use link::{Batch, ByteFaults, GarbageBursts, Stall, StallSchedule, Tracer, Vanishing};
use plant::Plant;
use pty::{OnOpen, PtyLink};

/// Why a rig could not start or stop cleanly.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// A config value is out of range.
    #[error("rig config: {0}")]
    Invalid(#[from] ConfigError),
    /// A config value names something unknown.
    #[error("rig config: {0}")]
    Config(String),
    /// A device could not be created (pty, symlink, port).
    #[error("{what}: {source}")]
    Io {
        /// What was being done, naming the device or path.
        what: String,
        /// What the OS said.
        #[source]
        source: io::Error,
    },
    /// A rig thread panicked.
    #[error("rig thread `{0}` panicked")]
    Panicked(String),
}

fn io_err(what: impl Into<String>) -> impl FnOnce(io::Error) -> RigError {
    let what = what.into();
    move |source| RigError::Io { what, source }
}

/// The devices of a rig, for [`RigHandle::link_stats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Device {
    /// The first jaw's Teensy (e0-e4).
    Teensy0,
    /// The second jaw's Teensy (e5-e9).
    Teensy1,
    /// The scale.
    Scale,
    /// All connections to the arm's command port.
    ArmCommand,
    /// All connections to the arm's report port.
    ArmReport,
}

/// The world's ground truth at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// World time, s (tracks rig time within a step).
    pub t_s: f64,
    /// Grams that have landed in the receiving cup.
    pub poured_g: f64,
    /// Grams that left the container and have not landed yet.
    pub in_flight_g: f64,
    /// Grams still in the container.
    pub remaining_g: f64,
    /// Wrist (joint 7) angle, rad.
    pub wrist_angle_rad: f64,
    /// Joint 7 velocity the arm commands, rad/s.
    pub wrist_velocity_rad_s: f64,
    /// Gripper opening, mm.
    pub gripper_opening_mm: f64,
    /// Arm state as `get_state` reports it (1 moving, 2 ready, 3 paused, 4 stopped).
    pub arm_state: u8,
    /// Arm mode in effect.
    pub arm_mode: u8,
    /// Controller error code (0 = none).
    pub error_code: u8,
    /// Controller warning code (0 = none).
    pub warn_code: u8,
}

/// What the world thread did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WorldCounts {
    /// 1 ms steps taken.
    pub steps: u64,
    /// Steps taken more than 5 ms after they were due.
    pub late_steps: u64,
    /// Largest lateness of a step, microseconds.
    pub max_lag_us: u64,
    /// Samples a device thread could not take in time (channel full) and that were dropped.
    pub sample_overflows: u64,
}

#[derive(Debug, Default)]
struct WorldStats {
    steps: AtomicU64,
    late_steps: AtomicU64,
    max_lag_us: AtomicU64,
    sample_overflows: AtomicU64,
}

/// The world and the arm controller, behind one lock.
type Shared = Plant;

/// SCHED_FIFO priority of the rig's threads, where granted: above robocap's I/O threads
/// ([`robocap_rt::IO_PRIORITY`]), below its control thread (80).
pub const RIG_PRIORITY: i32 = 70;

/// Namespace of [`Rig::start`].
pub struct Rig;

/// A running rig; stops when dropped.
pub struct RigHandle {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    threads: Vec<(String, JoinHandle<()>)>,
    clock: RigClock,
    link_dir: PathBuf,
    remove_link_dir: bool,
    teensy_paths: [PathBuf; 2],
    scale_path: PathBuf,
    current: [Arc<Mutex<Option<PathBuf>>>; 3],
    command_addr: SocketAddr,
    report_addr: SocketAddr,
    stats: [Arc<LinkStats>; 5],
    world_stats: Arc<WorldStats>,
}

/// Streams of the rig's seed (so adding draws in one part shifts no other).
mod stream {
    pub const TEENSY_BYTES: [u64; 2] = [0x7E_0001, 0x7E_0002];
    pub const TEENSY_CLOCK: [u64; 2] = [0x7E_1001, 0x7E_1002];
    pub const SCALE_BYTES: u64 = 0x5C_0001;
    pub const SCALE_LINES: u64 = 0x5C_0002;
    pub const TEENSY_STALL: [u64; 2] = [0x7E_2001, 0x7E_2002];
    pub const TEENSY_GARBAGE: [u64; 2] = [0x7E_3001, 0x7E_3002];
    pub const SCALE_BATCH: u64 = 0x5C_0003;
    pub const ARM_COMMAND: u64 = 0xA7_0000;
}

/// A fresh private folder for the symlinks.
fn private_link_dir() -> PathBuf {
    static N: AtomicU64 = AtomicU64::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!("robocap-rig.{}.{n}", std::process::id()))
}

/// The simulated world a rig with these settings starts with (container, substance, fill,
/// wrist at rest): what [`Rig::start`] builds first, so that a config can be checked without
/// starting devices and servers.
pub fn initial_world(s: &WorldSettings) -> Result<World, RigError> {
    let mut world =
        World::try_new(world_config(s)?).map_err(|e| RigError::Config(format!("world: {e}")))?;
    if let Some(deg) = s.initial_wrist_deg {
        plant::tilt_at_rest(&mut world, deg.to_radians());
    }
    Ok(world)
}

fn world_config(s: &WorldSettings) -> Result<WorldConfig, RigError> {
    let mut cfg = WorldConfig::default();
    if let Some(c) = &s.container {
        cfg.container = c
            .parse::<Container>()
            .map_err(|e| RigError::Config(format!("world.container: {e}")))?;
    }
    if let Some(x) = &s.substance {
        cfg.substance = x
            .parse::<Substance>()
            .map_err(|e| RigError::Config(format!("world.substance: {e}")))?;
    }
    if let Some(f) = s.fill_g {
        cfg.fill_g = f;
    }
    if let Some(d) = s.day {
        cfg.day = d;
    }
    if let Some(seed) = s.seed {
        cfg.seed = seed;
    }
    cfg.initial_opening_mm = s.initial_opening_mm;
    Ok(cfg)
}

/// A Teensy's link chain: tracer over garbage bursts over byte faults over stalls over
/// vanishing over the pty.
type TeensyChain = Tracer<GarbageBursts<ByteFaults<Stall<Vanishing<PtyLink>>>>>;

fn teensy_chain(
    name: &'static str,
    pty: PtyLink,
    rngs: [Rng; 3],
    f: &SerialFaults,
    stats: &Arc<LinkStats>,
) -> TeensyChain {
    let [bytes_rng, stall_rng, garbage_rng] = rngs;
    let stall = StallSchedule {
        per_s: f.stall_per_s,
        min_s: f.stall_ms[0] * 1e-3,
        max_s: f.stall_ms[1] * 1e-3,
        windows: f.stall.clone(),
    };
    Tracer::new(
        GarbageBursts::new(
            ByteFaults::new(
                Stall::new(
                    Vanishing::new(pty, f.vanish.clone(), stats.clone()),
                    stall_rng,
                    stall,
                    stats.clone(),
                ),
                bytes_rng,
                f.drop_p,
                f.corrupt_p,
                stats.clone(),
            )
            .with_garbage(f.garbage.clone()),
            garbage_rng,
            f.garbage_frame_p,
            f.garbage_mode,
            stats.clone(),
        ),
        name,
        stats.clone(),
    )
}

/// The scale's link chain: tracer over byte faults over batching over vanishing over the pty.
fn scale_chain(
    pty: PtyLink,
    rngs: [Rng; 2],
    f: &ScaleFaults,
    stats: &Arc<LinkStats>,
) -> Tracer<ByteFaults<Batch<Vanishing<PtyLink>>>> {
    let [bytes_rng, batch_rng] = rngs;
    Tracer::new(
        ByteFaults::new(
            Batch::new(
                Vanishing::new(pty, f.vanish.clone(), stats.clone()),
                batch_rng,
                f.batch_lines,
                f.batch_p,
                stats.clone(),
            ),
            bytes_rng,
            f.drop_p,
            f.corrupt_p,
            stats.clone(),
        ),
        "scale",
        stats.clone(),
    )
}

impl Rig {
    /// Starts the world, the devices and the servers (see the module docs).
    pub fn start(cfg: RigConfig) -> Result<RigHandle, RigError> {
        cfg.validate()?;
        let world = initial_world(&cfg.world)?;

        let (link_dir, remove_link_dir) = match &cfg.link_dir {
            Some(d) => (d.clone(), false),
            None => (private_link_dir(), true),
        };
        let created = !link_dir.exists();
        std::fs::create_dir_all(&link_dir)
            .map_err(io_err(format!("creating {}", link_dir.display())))?;
        let remove_link_dir = remove_link_dir || created;

        let stats: [Arc<LinkStats>; 5] = Default::default();
        let world_stats = Arc::new(WorldStats::default());
        let teensy_paths = [link_dir.join("teensy0"), link_dir.join("teensy1")];
        let scale_path = link_dir.join("scale");
        let cleanup = |e: RigError| {
            for p in teensy_paths.iter().chain([&scale_path]) {
                let _ = std::fs::remove_file(p);
            }
            if remove_link_dir {
                let _ = std::fs::remove_dir(&link_dir);
            }
            e
        };

        let open_pty = |path: &Path, on_open: OnOpen, stats: &Arc<LinkStats>| {
            PtyLink::open(path.to_owned(), on_open, stats.clone()).map_err(io_err(format!(
                "creating the pty behind {}",
                path.display()
            )))
        };
        let ptys = (|| {
            Ok::<_, RigError>([
                open_pty(&teensy_paths[0], OnOpen::default(), &stats[0])?,
                open_pty(&teensy_paths[1], OnOpen::default(), &stats[1])?,
                open_pty(
                    &scale_path,
                    OnOpen {
                        boot_s: cfg.scale_boot_s,
                        greeting: scale::banner(),
                    },
                    &stats[2],
                )?,
            ])
        })()
        .map_err(cleanup)?;
        let [pty0, pty1, pty_scale] = ptys;
        let current = [pty0.current(), pty1.current(), pty_scale.current()];

        let bind = |port: u16, what: &str| {
            TcpListener::bind(SocketAddr::new(cfg.bind, port)).map_err(io_err(format!(
                "binding the arm's {what} port {}:{port}",
                cfg.bind
            )))
        };
        let listeners = (|| {
            Ok::<_, RigError>((
                bind(cfg.command_port, "command")?,
                bind(cfg.report_port, "report")?,
            ))
        })();
        let (command_listener, report_listener) = match listeners {
            Ok(l) => l,
            Err(e) => {
                drop((pty0, pty1, pty_scale));
                return Err(cleanup(e));
            }
        };
        let command_addr = command_listener
            .local_addr()
            .map_err(io_err("reading the command port's address"))?;
        let report_addr = report_listener
            .local_addr()
            .map_err(io_err("reading the report port's address"))?;

        let master = Rng::seed_from_u64(cfg.seed);
        let fork = |s: u64| master.clone().fork(s);
        let f = &cfg.faults;
        let links = [
            teensy_chain(
                "teensy0",
                pty0,
                [
                    fork(stream::TEENSY_BYTES[0]),
                    fork(stream::TEENSY_STALL[0]),
                    fork(stream::TEENSY_GARBAGE[0]),
                ],
                &f.teensy0,
                &stats[0],
            ),
            teensy_chain(
                "teensy1",
                pty1,
                [
                    fork(stream::TEENSY_BYTES[1]),
                    fork(stream::TEENSY_STALL[1]),
                    fork(stream::TEENSY_GARBAGE[1]),
                ],
                &f.teensy1,
                &stats[1],
            ),
        ];
        let scale_link = scale_chain(
            pty_scale,
            [fork(stream::SCALE_BYTES), fork(stream::SCALE_BATCH)],
            &f.scale,
            &stats[2],
        );

        let clock = RigClock::start();
        let stop = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Mutex::new(Plant::new(world, ArmModel::new(&f.arm))));
        let mut threads = Vec::new();
        let mut spawn = |name: &str, body: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(format!("rig-{name}"))
                .spawn(move || {
                    // The rig stands in for boards and an arm that do not share the host's
                    // CPU: where the OS allows, a host load must not slow the simulated
                    // hardware itself (what robocap meets is the delivery, not the boards).
                    let _ = robocap_rt::request_priority(RIG_PRIORITY);
                    body()
                })
                .map(|h| threads.push((name.to_owned(), h)))
                .map_err(io_err(format!("spawning the rig's {name} thread")))
        };

        let (t0_tx, t0_rx) = mpsc::sync_channel(64);
        let (t1_tx, t1_rx) = mpsc::sync_channel(64);
        let (s_tx, s_rx) = mpsc::sync_channel(16);
        let e = &f.electrodes;
        let [link0, link1] = links;
        let started = (|| {
            for (jaw, (rx, link)) in [(t0_rx, link0), (t1_rx, link1)].into_iter().enumerate() {
                let dev = teensy::TeensyDevice::new(
                    jaw,
                    teensy::TeensyClock::new(fork(stream::TEENSY_CLOCK[jaw])),
                    &e.stuck,
                    &e.saturated,
                    e.from_s,
                );
                spawn(
                    &format!("teensy{jaw}"),
                    Box::new(move || engine::run_teensy(rx, dev, link, clock)),
                )?;
            }
            let dev = scale::ScaleDevice::new(
                fork(stream::SCALE_LINES),
                f.scale.garbage_p,
                f.scale.overload.clone(),
            );
            spawn(
                "scale",
                Box::new(move || engine::run_scale(s_rx, dev, scale_link, clock)),
            )?;
            let ctx = Arc::new(xarm_server::ServerCtx {
                shared: shared.clone(),
                clock,
                stop: stop.clone(),
                faults: f.arm.clone(),
                rng: fork(stream::ARM_COMMAND),
                command_stats: stats[3].clone(),
                report_stats: stats[4].clone(),
            });
            let c = ctx.clone();
            spawn(
                "arm-command",
                Box::new(move || xarm_server::serve_command(command_listener, c)),
            )?;
            spawn(
                "arm-report",
                Box::new(move || xarm_server::serve_report(report_listener, ctx)),
            )?;
            let (sh, st, ws) = (shared.clone(), stop.clone(), world_stats.clone());
            spawn(
                "world",
                Box::new(move || {
                    engine::run_world(
                        sh,
                        clock,
                        st,
                        engine::Outputs {
                            teensy: [t0_tx, t1_tx],
                            scale: s_tx,
                        },
                        ws,
                    )
                }),
            )?;
            Ok::<_, RigError>(())
        })();

        let handle = RigHandle {
            shared,
            stop,
            threads,
            clock,
            link_dir,
            remove_link_dir,
            teensy_paths,
            scale_path,
            current,
            command_addr,
            report_addr,
            stats,
            world_stats,
        };
        started?;
        tracing::info!(
            teensy0 = %handle.teensy_paths[0].display(),
            teensy1 = %handle.teensy_paths[1].display(),
            scale = %handle.scale_path.display(),
            command = %handle.command_addr,
            report = %handle.report_addr,
            "rig started"
        );
        Ok(handle)
    }
}

impl RigHandle {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The stable path of Teensy `jaw` (0 or 1): a symlink to its pty, absent while the
    /// device has vanished.
    ///
    /// # Panics
    /// If `jaw > 1`.
    pub fn teensy_path(&self, jaw: usize) -> &Path {
        &self.teensy_paths[jaw]
    }

    /// The stable path of the scale (a symlink to its pty).
    pub fn scale_path(&self) -> &Path {
        &self.scale_path
    }

    /// The folder of the symlinks.
    pub fn link_dir(&self) -> &Path {
        &self.link_dir
    }

    /// The pty (`/dev/pts/N`) behind Teensy `jaw` now; `None` while it has vanished.
    pub fn teensy_pty(&self, jaw: usize) -> Option<PathBuf> {
        self.current[jaw].lock().ok()?.clone()
    }

    /// The pty behind the scale now.
    pub fn scale_pty(&self) -> Option<PathBuf> {
        self.current[2].lock().ok()?.clone()
    }

    /// The arm's command port (private protocol).
    pub fn command_addr(&self) -> SocketAddr {
        self.command_addr
    }

    /// The arm's report port (30003-style real reports every 10 ms).
    pub fn report_addr(&self) -> SocketAddr {
        self.report_addr
    }

    /// Seconds since the rig started.
    pub fn time_s(&self) -> f64 {
        self.clock.now_s()
    }

    /// The world's ground truth now.
    pub fn truth(&self) -> Truth {
        let mut g = self.lock();
        let (error_code, warn_code) = g.arm.err_warn();
        let wrist_velocity_rad_s = g.arm.joint_velocities()[6];
        let s = &mut *g;
        Truth {
            t_s: s.world.time_s(),
            poured_g: s.world.poured_g(),
            in_flight_g: s.world.in_flight_g(),
            remaining_g: s.world.remaining_g(),
            wrist_angle_rad: s.world.wrist_angle_rad(),
            wrist_velocity_rad_s,
            gripper_opening_mm: s.world.gripper_opening_mm(),
            arm_state: s.arm.state(),
            arm_mode: s.arm.mode(),
            error_code,
            warn_code,
        }
    }

    /// Runs `f` on the world under the rig's lock (the world thread waits meanwhile: keep it
    /// short).
    pub fn with_world<R>(&self, f: impl FnOnce(&mut World) -> R) -> R {
        f(&mut self.lock().world)
    }

    /// What a device's link chain did so far.
    pub fn link_stats(&self, device: Device) -> LinkCounts {
        self.live_link_stats(device).counts()
    }

    /// A device's counters themselves: they outlive the rig, so reading them after
    /// [`RigHandle::stop`] gives final numbers that no send in flight can skew (byte-for-byte
    /// accounting in tests).
    pub fn live_link_stats(&self, device: Device) -> Arc<LinkStats> {
        let i = match device {
            Device::Teensy0 => 0,
            Device::Teensy1 => 1,
            Device::Scale => 2,
            Device::ArmCommand => 3,
            Device::ArmReport => 4,
        };
        self.stats[i].clone()
    }

    /// What the world thread did so far.
    pub fn world_stats(&self) -> WorldCounts {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        WorldCounts {
            steps: g(&self.world_stats.steps),
            late_steps: g(&self.world_stats.late_steps),
            max_lag_us: g(&self.world_stats.max_lag_us),
            sample_overflows: g(&self.world_stats.sample_overflows),
        }
    }

    /// Stops every thread, closes the ptys and ports, removes the symlinks (and the folder if
    /// the rig made it).
    pub fn stop(mut self) -> Result<(), RigError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), RigError> {
        self.stop.store(true, Ordering::SeqCst);
        let mut panicked = None;
        // The world thread first: when it ends, its channels close and the devices end.
        self.threads.sort_by_key(|(name, _)| name != "world");
        for (name, h) in self.threads.drain(..) {
            if h.join().is_err() && panicked.is_none() {
                panicked = Some(name);
            }
        }
        for p in self.teensy_paths.iter().chain([&self.scale_path]) {
            let _ = std::fs::remove_file(p);
        }
        if self.remove_link_dir {
            let _ = std::fs::remove_dir(&self.link_dir);
        }
        match panicked {
            Some(name) => Err(RigError::Panicked(name)),
            None => Ok(()),
        }
    }
}

impl Drop for RigHandle {
    fn drop(&mut self) {
        if !self.threads.is_empty() {
            let _ = self.shutdown();
        }
    }
}
