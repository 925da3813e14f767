//! The bring-up and operator subcommands: `check`, `zero`, `estop`, `clear`, `monitor`,
//! `send-policy`.

use super::*;

/// The description a bring-up tool runs on.
fn tool_bus(bus: Option<&Path>, iface: &str) -> Result<RobotBusDescription, CliError> {
    match bus {
        Some(path) => Ok(RobotBusDescription::read(path)
            .map_err(|e| format!("--bus {}: {e}", path.display()))?),
        None => Ok(RobotBusDescription::builtin(Topology::HipsAndKnees, iface)),
    }
}

fn joint_of(name: &str) -> Result<Joint, CliError> {
    Joint::ALL
        .into_iter()
        .find(|&j| joint_key(j) == name)
        .ok_or_else(|| format!("joint {name:?}: one of hip_l, knee_l, hip_r, knee_r").into())
}

// A 1 kHz loop on the wall clock for a bring-up tool: `each` runs every cycle with the time,
// µs since the start, until it returns false or `stop` is set.
fn cycle_loop(stop: &AtomicBool, mut each: impl FnMut(Instant) -> bool) {
    use std::sync::atomic::Ordering;
    let start = std::time::Instant::now();
    let mut k: u64 = 1;
    while !stop.load(Ordering::Relaxed) {
        let deadline = start + Duration::from_micros(k * 1_000);
        if let Some(wait) = deadline.checked_duration_since(std::time::Instant::now()) {
            thread::sleep(wait);
        }
        let now = Instant::from_ticks(start.elapsed().as_micros() as u64 + 1_000);
        if !each(now) {
            break;
        }
        k += 1;
    }
}

/// `footfall-controller check`: returns whether every node answered.
pub fn run_check(args: &CheckArgs, stop: &AtomicBool) -> Result<bool, CliError> {
    let bus = tool_bus(args.bus.as_deref(), &args.iface)?;
    let can = open_bus(&bus, [0.0; 4])?;
    let interfaces = bus.buses.iter().map(|b| b.interface.clone()).collect();
    let mut check = Check::new(can, bus.robot, interfaces);
    let guided = args.duration_s.is_none() && io::IsTerminal::is_terminal(&io::stdin());
    let duration_us = match args.duration_s {
        Some(s) if s.is_finite() && s > 0.0 => Some((s * 1e6) as u64),
        Some(s) => return Err(format!("--duration-s {s}: must be > 0").into()),
        None if guided => None,
        None => Some(5_000_000),
    };
    eprintln!(
        "footfall-controller check: {} joints on {} bus(es), torque off on every drive",
        bus.robot.topology.joints().len(),
        bus.robot.buses
    );
    for (b, l) in bus.buses.iter().zip(loads(&bus.robot)) {
        eprintln!(
            "  {}: walking at 1 kHz takes {:.1} % nominal, {:.1} % worst case (budget {:.0} %)",
            b.interface,
            100.0 * l.nominal,
            100.0 * l.worst_case,
            100.0 * LOAD_BUDGET
        );
    }
    // The operator's answers, from a thread (stdin blocks).
    let (tx, rx) = mpsc::channel::<String>();
    if guided {
        thread::spawn(move || {
            for line in io::stdin().lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
    }
    let joints: Vec<Joint> = bus.robot.topology.joints().to_vec();
    let mut stage = 0usize; // 2 per joint: move, then zero
    let mut before = None;
    let mut edits: Vec<String> = Vec::new();
    let mut reported_missing = false;
    let mut all_answered = false;
    let mut last_print_us = 0u64;
    cycle_loop(stop, |now| {
        check.cycle(now);
        let t_us = now.as_ticks();
        if t_us >= MISSING_AFTER_US + 100_000 && !reported_missing {
            reported_missing = true;
            let missing = check.missing(now);
            all_answered = missing.is_empty();
            for m in &missing {
                eprintln!("  NOT ANSWERING: {}", check.advice(*m));
            }
            if missing.is_empty() {
                eprintln!("  every node answers");
            }
            for line in check.odrive_lines(now) {
                eprintln!("  {line}");
            }
            if guided && let Some(&j) = joints.first() {
                eprintln!("\n{}: {}, then press Enter", joint_key(j), pose_words(j).1);
                before = check.angle_rad(j);
            }
        }
        if t_us.saturating_sub(last_print_us) >= 100_000 {
            last_print_us = t_us;
            if !guided || !reported_missing {
                eprintln!("{}", check.status_line());
            }
        }
        if guided
            && reported_missing
            && let Ok(_line) = rx.try_recv()
        {
            let joint = joints[stage / 2];
            let d = *bus.robot.joint(joint);
            let now_rad = check.angle_rad(joint);
            if stage.is_multiple_of(2) {
                match (before, now_rad) {
                    (Some(b), Some(a)) => match direction(b, a) {
                        Direction::Right => {
                            eprintln!("  {}: the angle grew: right", joint_key(joint))
                        }
                        Direction::Reversed => {
                            eprintln!(
                                "  {}: the angle fell: the sign is reversed",
                                joint_key(joint)
                            );
                            edits.push(format!("joints.{}.sign = {}", joint_key(joint), -d.sign));
                        }
                        Direction::DidNotMove => eprintln!(
                            "  {}: it moved {:.3} rad, less than {MOVED_RAD}: move it further next time",
                            joint_key(joint),
                            a - b
                        ),
                    },
                    _ => eprintln!("  {}: no reading: see above", joint_key(joint)),
                }
                eprintln!(
                    "{}: hold {}, then press Enter",
                    joint_key(joint),
                    pose_words(joint).0
                );
            } else {
                if let Some(r) = now_rad {
                    let offset = zero_offset(&d, r, 0.0);
                    eprintln!("  {}: reads {r:+.4} rad at zero", joint_key(joint));
                    if (offset - d.zero_offset_rad).abs() > 1e-3 {
                        edits.push(format!(
                            "joints.{}.zero_offset_rad = {offset:.4}",
                            joint_key(joint)
                        ));
                    }
                }
                if let Some(&next) = joints.get(stage / 2 + 1) {
                    eprintln!(
                        "\n{}: {}, then press Enter",
                        joint_key(next),
                        pose_words(next).1
                    );
                    before = check.angle_rad(next);
                }
            }
            stage += 1;
            if stage == 2 * joints.len() {
                return false;
            }
        }
        match duration_us {
            Some(d) if t_us >= d => {
                all_answered = check.missing(now).is_empty();
                false
            }
            _ => true,
        }
    });
    if guided {
        if edits.is_empty() {
            eprintln!("\nthe description's signs and zeros are right");
        } else {
            eprintln!("\nwrite into the description:");
            for e in &edits {
                eprintln!("  {e}");
            }
        }
    }
    Ok(all_answered)
}

/// `footfall-controller zero JOINT`.
pub fn run_zero(args: &ZeroArgs, stop: &AtomicBool) -> Result<(), CliError> {
    let joint = joint_of(&args.joint)?;
    let bus = tool_bus(Some(&args.bus), "")?;
    if !bus.robot.topology.has(joint) {
        return Err(format!("the robot of {} has no {}", args.bus.display(), args.joint).into());
    }
    let can = open_bus(&bus, [0.0; 4])?;
    let interfaces = bus.buses.iter().map(|b| b.interface.clone()).collect();
    let mut check = Check::new(can, bus.robot, interfaces);
    let d = *bus.robot.joint(joint);
    let zero_frame = check.robot().drives().and_then(|d| d.zero_frame(joint));
    let mut reading = None;
    let mut sent_zero = false;
    cycle_loop(stop, |now| {
        check.cycle(now);
        let t_us = now.as_ticks();
        // 0.2 s of rest mode, then the drive's zero, then 0.3 s to read it back.
        if t_us >= 200_000 && !sent_zero {
            sent_zero = true;
            // On the drive's bus: another bus may have a drive of the same id.
            if let Some((bus, frame)) = zero_frame.and_then(|f| Some((f.bus, f.frame.to_can()?))) {
                let _ = footfall_hal::bus::StampedReceive::transmit_on(
                    check.robot().can_mut(),
                    bus,
                    &frame,
                );
            }
        }
        if t_us >= 500_000 {
            reading = check.angle_rad(joint);
            return false;
        }
        true
    });
    let key = joint_key(joint);
    let Some(r) = reading else {
        let missing = Missing::Joint(joint);
        return Err(format!("no reading: {}", check.advice(missing)).into());
    };
    match d.drive {
        Drive::Mit { .. } => eprintln!(
            "{key}: the drive set its zero here; the joint now reads {r:+.4} rad (its zero_offset_rad is {})",
            d.zero_offset_rad
        ),
        Drive::ODrive { .. } | Drive::Footfall => eprintln!(
            "{key}: a {} drive has no zero command over CAN; held at zero it reads {r:+.4} rad: \
             write joints.{key}.zero_offset_rad = {:.4}",
            if matches!(d.drive, Drive::Footfall) {
                "Footfall"
            } else {
                "ODrive 0.6"
            },
            zero_offset(&d, r, 0.0)
        ),
    }
    Ok(())
}

// A tool's socket on the boom's bus (where the controller is): the description's, or
// Footfall's robot on `--iface`, hearing only what passes `filters`: a socket that hears the
// walk and is not read while the tool sends fills, and the kernel drops what comes next.
fn open_tool(args: &BusArgs, filters: &[Filter]) -> Result<SocketBus, CliError> {
    let iface = match &args.bus {
        Some(path) => {
            let bus =
                RobotBusDescription::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
            let boom = usize::from(bus.robot.boom_bus);
            bus.buses
                .get(boom)
                .map(|b| b.interface.clone())
                .ok_or("the description has no boom bus")?
        }
        None => args.iface.clone(),
    };
    open_with_filters(&iface, filters)
}

/// `footfall-controller estop`: the emergency stop until `stop`.
pub fn run_estop(args: &BusArgs, stop: &AtomicBool) -> Result<u64, CliError> {
    // It hears nothing: the stop is all it does.
    let mut can = open_tool(args, &[Filter::exact(EMERGENCY_STOP)])?;
    eprintln!("emergency stop sent every 100 ms; Ctrl-C to stop sending (the stop stays latched)");
    Ok(crate::tools::emergency_stop(&mut can, stop)?)
}

/// The monitor's socket receive buffer, bytes (the kernel caps it without CAP_NET_ADMIN).
pub const MONITOR_RCVBUF_BYTES: usize = 16 << 20;

/// `footfall-controller monitor`: watches until Ctrl-C or `--frames`; what it saw.
pub fn run_monitor(
    args: &MonitorArgs,
    stop: &AtomicBool,
) -> Result<crate::monitor::MonitorStats, CliError> {
    use crate::monitor::{Monitor, Sinks, Until, WatchOptions, decoder_for, watch};
    let description = match &args.bus {
        Some(path) => {
            RobotBusDescription::read(path).map_err(|e| format!("{}: {e}", path.display()))?
        }
        None => RobotBusDescription::builtin(Topology::HipsAndKnees, &args.iface),
    };
    let mut extra = Vec::new();
    for path in &args.dbc {
        extra.push(
            fs::read_to_string(path)
                .map_err(|e| format!("--dbc {}: cannot read it: {e}", path.display()))?,
        );
    }
    let decoder = decoder_for(&description.robot, &extra).map_err(|e| format!("--dbc: {e}"))?;
    let mut buses = Vec::new();
    for bus in &description.buses {
        let can = open_with_filters(&bus.interface, Role::Monitor.filters())?;
        // Room for seconds of a busy bus while the terminal scrolls.
        let _ = footfall_hal::socketcan::set_receive_buffer(can.socket(), MONITOR_RCVBUF_BYTES);
        buses.push((bus.interface.clone(), can));
    }
    let bitrate = description.buses.first().map_or(1_000_000, |b| b.bitrate);
    let mut sinks = Sinks {
        print: args.each,
        ..Sinks::default()
    };
    if let Some(path) = &args.candump {
        let file = fs::File::create(path)
            .map_err(|e| format!("--candump {}: cannot create it: {e}", path.display()))?;
        sinks.candump = Some(Box::new(io::BufWriter::new(file)));
    }
    if let Some(path) = &args.log {
        sinks.log = Some(
            Recorder::start(path, recorder::Limits::default())
                .map_err(|e| format!("--log {}: {e}", path.display()))?,
        );
    }
    let names: Vec<&str> = buses.iter().map(|(i, _)| i.as_str()).collect();
    eprintln!("watching {}; Ctrl-C to stop", names.join(" and "));
    let mut monitor = Monitor::new(decoder);
    let until = args.frames.map_or(Until::Stopped, Until::Frames);
    let mut out = io::stdout();
    watch(
        &mut buses,
        &mut monitor,
        &mut sinks,
        WatchOptions {
            bitrate,
            every: Duration::from_secs_f64(args.every),
            until,
        },
        stop,
        |table| {
            let _ = writeln!(out, "{table}");
        },
    )
    .map_err(|e| format!("writing the frames: {e}"))?;
    if let Some(log) = sinks.log.take() {
        log.finish().map_err(|e| format!("--log: {e}"))?;
    }
    let lost: u64 = buses.iter().map(|(_, b)| u64::from(b.kernel_drops())).sum();
    monitor.note_lost(lost);
    Ok(monitor.stats().clone())
}

/// `footfall-controller clear`: the operator's clear, and what the controller reports after it.
pub fn run_clear(
    args: &BusArgs,
    stop: &AtomicBool,
) -> Result<crate::tools::ClearOutcome, CliError> {
    // The controller's heartbeat and any stop still being sent.
    let heard = [
        Filter {
            id: footfall_hal::protocol::ids::HEARTBEAT_BASE,
            mask: 0x780,
        },
        Filter::exact(EMERGENCY_STOP),
    ];
    let mut can = open_tool(args, &heard)?;
    let on = match &args.bus {
        Some(path) => format!("the boom's bus of {}", path.display()),
        None => args.iface.clone(),
    };
    Ok(crate::tools::clear(&mut can, &on, stop)?)
}

/// `footfall-controller send-policy`: the transfer, with progress.
pub fn run_send_policy(
    args: &SendPolicyArgs,
    stop: &AtomicBool,
) -> Result<crate::tools::SendOutcome, CliError> {
    let blob = fs::read(&args.policy)
        .map_err(|e| format!("cannot read {}: {e}", args.policy.display()))?;
    // The controller's answers only.
    let mut can = open_tool(&args.bus, &[Filter::exact(BLOB_STATUS)])?;
    let period = crate::tools::segment_period();
    eprintln!(
        "sending {} ({} bytes, {} segments, {:.0} s)",
        args.policy.display(),
        blob.len(),
        blob.len().div_ceil(7) + 1,
        (blob.len().div_ceil(7) + 1) as f64 * period.as_secs_f64()
    );
    let outcome = crate::tools::send_policy(&mut can, &blob, period, stop, |sent, total| {
        if sent % 100 == 0 || sent == total {
            eprint!("\r  {sent}/{total} segments");
        }
    })?;
    eprintln!();
    Ok(outcome)
}
