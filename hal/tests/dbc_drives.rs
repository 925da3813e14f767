//! `odrive-cansimple.dbc` and `mit.dbc` against the drive codecs (`hal/src/drives`).
//!
//! Both files are parsed with `can-dbc`, and their signals read with `footfall_hal::dbc`, the
//! decoder `footfall-controller monitor` shows a live bus with, written from the DBC rules. Frames the codecs emit must decode through
//! the DBC to the values they were made from: exactly for ODrive's integers and floats, within
//! one quantisation step for MIT's scaled fields. Each message's identifier and length must be
//! the codec's, so a moved, resized or rescaled signal on either side fails here.

use std::sync::LazyLock;

use can_dbc::{ByteOrder, Dbc, Message, MessageId as DbcId, Signal, SignalExtendedValueType};
use footfall_hal::dbc::bit_positions;

// The library's decoder, on frames the codecs wrote (always long enough).
fn raw(s: &can_dbc::Signal, data: &[u8]) -> u64 {
    footfall_hal::dbc::raw(s, data).expect("the signal fits the frame")
}

fn physical(s: &can_dbc::Signal, data: &[u8]) -> f64 {
    footfall_hal::dbc::physical(s, data).expect("the signal fits the frame")
}
use footfall_hal::drives::mit::{self, MitCommand, MitRanges, MitReply};
use footfall_hal::drives::odrive::{
    self, AxisState, CONTROL_MODE_TORQUE, Cmd, EncoderEstimates, Heartbeat, INPUT_MODE_PASSTHROUGH,
};
use proptest::prelude::*;

/// The ODrive node ids and MIT drive ids the files are written for.
const NODES: [u8; 4] = [2, 3, 4, 5];
/// A MIT drive's replies come on this plus its id.
const MIT_MASTER_BASE: u16 = 0x0F0;
const R: MitRanges = MitRanges::MINI_CHEETAH;

fn parse(name: &str, text: &str) -> Dbc {
    Dbc::try_from(text).unwrap_or_else(|e| panic!("{name} does not parse: {e:?}"))
}

fn odrive_dbc() -> &'static Dbc {
    static DBC: LazyLock<Dbc> = LazyLock::new(|| {
        parse(
            "odrive-cansimple.dbc",
            include_str!("../odrive-cansimple.dbc"),
        )
    });
    &DBC
}

fn mit_dbc() -> &'static Dbc {
    static DBC: LazyLock<Dbc> = LazyLock::new(|| parse("mit.dbc", include_str!("../mit.dbc")));
    &DBC
}

fn message(dbc: &Dbc, id: u16) -> &Message {
    dbc.messages
        .iter()
        .find(|m| m.id == DbcId::Standard(id))
        .unwrap_or_else(|| panic!("no message 0x{id:03X} in the DBC"))
}

fn signal<'a>(dbc: &'a Dbc, id: u16, name: &str) -> &'a Signal {
    dbc.signal_by_name(DbcId::Standard(id), name)
        .unwrap_or_else(|| panic!("0x{id:03X}.{name} missing from the DBC"))
}

fn value_table(dbc: &Dbc, id: u16, name: &str) -> Vec<(i64, String)> {
    dbc.value_descriptions_for_signal(DbcId::Standard(id), name)
        .unwrap_or_else(|| panic!("no VAL_ for 0x{id:03X}.{name}"))
        .iter()
        .map(|v| (v.id, v.description.clone()))
        .collect()
}

fn numeric(v: &can_dbc::NumericValue) -> f64 {
    match *v {
        can_dbc::NumericValue::Uint(u) => u as f64,
        can_dbc::NumericValue::Int(i) => i as f64,
        can_dbc::NumericValue::Double(d) => d,
    }
}

#[test]
fn signals_fit_their_frames_and_do_not_overlap() {
    for (file, dbc) in [("odrive", odrive_dbc()), ("mit", mit_dbc())] {
        for m in &dbc.messages {
            let mut used = 0u64;
            for s in &m.signals {
                let what = format!("{file}: {}.{}", m.name, s.name);
                let mut mask = 0u64;
                for at in bit_positions(s) {
                    assert!(at < 8 * m.size, "{what} reaches bit {at}");
                    mask |= 1 << at;
                }
                assert_eq!(
                    u64::from(mask.count_ones()),
                    s.size,
                    "{what} folds on itself"
                );
                assert_eq!(used & mask, 0, "{what} overlaps another signal");
                used |= mask;
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// ODrive CANSimple.

/// The subset: the command, ODrive's DBC names for it and its signals, and whether the axis
/// sends it.
type Command = (Cmd, &'static str, &'static [&'static str], bool);
const COMMANDS: [Command; 7] = [
    (
        Cmd::Heartbeat,
        "Heartbeat",
        &[
            "Axis_Error",
            "Axis_State",
            "Procedure_Result",
            "Trajectory_Done_Flag",
        ],
        true,
    ),
    (Cmd::Estop, "Estop", &[], false),
    (
        Cmd::SetAxisState,
        "Set_Axis_State",
        &["Axis_Requested_State"],
        false,
    ),
    (
        Cmd::GetEncoderEstimates,
        "Get_Encoder_Estimates",
        &["Pos_Estimate", "Vel_Estimate"],
        true,
    ),
    (
        Cmd::SetControllerMode,
        "Set_Controller_Mode",
        &["Control_Mode", "Input_Mode"],
        false,
    ),
    (
        Cmd::SetInputTorque,
        "Set_Input_Torque",
        &["Input_Torque"],
        false,
    ),
    (Cmd::ClearErrors, "Clear_Errors", &["Identify"], false),
];

fn id(node: u8, cmd: Cmd) -> u16 {
    odrive::frame_id(node, cmd).unwrap()
}

fn node() -> impl Strategy<Value = u8> {
    prop::sample::select(NODES.to_vec())
}

#[test]
fn odrive_messages_have_the_codec_identifiers_lengths_and_senders() {
    let dbc = odrive_dbc();
    assert_eq!(dbc.messages.len(), NODES.len() * COMMANDS.len());
    for node in NODES {
        let axis = format!("ODrive_Axis{node}");
        for (cmd, name, signals, from_axis) in COMMANDS {
            let m = message(dbc, id(node, cmd));
            assert_eq!(m.name, format!("Axis{node}_{name}"));
            assert_eq!(m.size, cmd.data_len() as u64, "{} length", m.name);
            let names: Vec<&str> = m.signals.iter().map(|s| s.name.as_str()).collect();
            assert_eq!(names, signals, "{}", m.name);
            let (sender, receiver) = if from_axis {
                (axis.as_str(), "Master")
            } else {
                ("Master", axis.as_str())
            };
            assert_eq!(m.transmitter.as_deref(), Some(sender), "{}", m.name);
            for s in &m.signals {
                assert_eq!(s.receivers, [receiver], "{}.{}", m.name, s.name);
                assert_eq!(
                    s.byte_order,
                    ByteOrder::LittleEndian,
                    "{}.{}",
                    m.name,
                    s.name
                );
                assert_eq!(s.value_type, can_dbc::ValueType::Unsigned, "{}", s.name);
                assert_eq!((s.factor, s.offset), (1.0, 0.0), "{}.{}", m.name, s.name);
            }
        }
        let identify = signal(dbc, id(node, Cmd::ClearErrors), "Identify");
        assert_eq!(
            (identify.start_bit, identify.size),
            (0, 8),
            "one Identify byte"
        );
    }
    let nodes: Vec<&str> = dbc.nodes.iter().map(|n| n.0.as_str()).collect();
    assert_eq!(
        nodes,
        [
            "Master",
            "ODrive_Axis2",
            "ODrive_Axis3",
            "ODrive_Axis4",
            "ODrive_Axis5"
        ]
    );
}

#[test]
fn odrive_floats_are_marked_and_carry_their_units() {
    let dbc = odrive_dbc();
    let floats = [
        (Cmd::GetEncoderEstimates, "Pos_Estimate", "rev"),
        (Cmd::GetEncoderEstimates, "Vel_Estimate", "rev/s"),
        (Cmd::SetInputTorque, "Input_Torque", "Nm"),
    ];
    for node in NODES {
        for (cmd, name, unit) in floats {
            let s = signal(dbc, id(node, cmd), name);
            assert_eq!((s.start_bit % 32, s.size), (0, 32), "{name}");
            assert_eq!(s.unit, unit, "{name}");
        }
    }
    // Exactly those signals are floats; every other is an integer.
    for m in &dbc.messages {
        for s in &m.signals {
            let float = floats.iter().any(|f| f.1 == s.name);
            let marked = dbc.extended_value_type_for_signal(m.id, &s.name);
            assert_eq!(
                marked == Some(&SignalExtendedValueType::IEEEfloat32Bit),
                float,
                "{}.{}: {marked:?}",
                m.name,
                s.name
            );
        }
    }
    assert_eq!(
        dbc.signal_extended_value_type_list.len(),
        NODES.len() * floats.len()
    );
}

#[test]
fn odrive_value_tables_name_the_codec_constants() {
    let dbc = odrive_dbc();
    for node in NODES {
        for (cmd, name) in [
            (Cmd::Heartbeat, "Axis_State"),
            (Cmd::SetAxisState, "Axis_Requested_State"),
        ] {
            let table = value_table(dbc, id(node, cmd), name);
            let find = |code: u8| {
                table
                    .iter()
                    .find(|v| v.0 == i64::from(code))
                    .map(|v| v.1.as_str())
            };
            assert_eq!(find(AxisState::Idle.code()), Some("IDLE"));
            assert_eq!(
                find(AxisState::ClosedLoopControl.code()),
                Some("CLOSED_LOOP_CONTROL")
            );
            // The codec names those two and keeps every other state by its number.
            for (code, state_name) in &table {
                let state = AxisState::from_code(u8::try_from(*code).unwrap());
                assert_eq!(state.code() as i64, *code);
                let named = matches!(state, AxisState::Idle | AxisState::ClosedLoopControl);
                assert_eq!(
                    named,
                    ["IDLE", "CLOSED_LOOP_CONTROL"].contains(&state_name.as_str())
                );
            }
        }
        let modes = id(node, Cmd::SetControllerMode);
        let entry = |name, code: u32| {
            value_table(dbc, modes, name)
                .into_iter()
                .find(|v| v.0 == i64::from(code))
                .map(|v| v.1)
        };
        assert_eq!(
            entry("Control_Mode", CONTROL_MODE_TORQUE).as_deref(),
            Some("TORQUE_CONTROL")
        );
        assert_eq!(
            entry("Input_Mode", INPUT_MODE_PASSTHROUGH).as_deref(),
            Some("PASSTHROUGH")
        );
        // Axis_Error is a bit field: its table names single bits.
        let errors = value_table(dbc, id(node, Cmd::Heartbeat), "Axis_Error");
        assert_eq!(errors[0], (0, "NONE".to_owned()));
        assert!(errors[1..].iter().all(|v| (v.0 as u64).is_power_of_two()));
        assert!(errors.contains(&(0x0100_0000, "WATCHDOG_TIMER_EXPIRED".to_owned())));
    }
}

#[test]
fn a_published_heartbeat_reads_as_odrive_reads_it() {
    // The odrive_can package's example: Axis_Error 1, Axis_State 11 (HOMING).
    let dbc = odrive_dbc();
    let data = [0x01, 0, 0, 0, 0x0B, 0, 0, 0];
    let hb = id(2, Cmd::Heartbeat);
    assert_eq!(raw(signal(dbc, hb, "Axis_Error"), &data), 1);
    let state = raw(signal(dbc, hb, "Axis_State"), &data) as i64;
    let table = value_table(dbc, hb, "Axis_State");
    assert_eq!(table.iter().find(|v| v.0 == state).unwrap().1, "HOMING");
    assert_eq!(
        Heartbeat::parse(&data).unwrap().axis_state,
        AxisState::Other(11)
    );
}

#[test]
fn every_axis_state_request_agrees() {
    let dbc = odrive_dbc();
    for node in NODES {
        let s = signal(dbc, id(node, Cmd::SetAxisState), "Axis_Requested_State");
        for code in 0..=u8::MAX {
            let data = odrive::axis_state_request(AxisState::from_code(code));
            assert_eq!(data.len(), Cmd::SetAxisState.data_len());
            assert_eq!(raw(s, &data), u64::from(code), "node {node}, state {code}");
        }
    }
}

#[test]
fn the_torque_control_mode_agrees() {
    let dbc = odrive_dbc();
    let data = odrive::torque_control_mode();
    assert_eq!(data.len(), Cmd::SetControllerMode.data_len());
    for node in NODES {
        let s = |name| signal(dbc, id(node, Cmd::SetControllerMode), name);
        assert_eq!(
            raw(s("Control_Mode"), &data),
            u64::from(CONTROL_MODE_TORQUE)
        );
        assert_eq!(
            raw(s("Input_Mode"), &data),
            u64::from(INPUT_MODE_PASSTHROUGH)
        );
    }
}

proptest! {
    #[test]
    fn heartbeats_agree(
        node in node(), axis_error in any::<u32>(), state in any::<u8>(),
        procedure_result in any::<u8>(), trajectory_done in any::<bool>(),
    ) {
        let dbc = odrive_dbc();
        let hb = Heartbeat {
            axis_error,
            axis_state: AxisState::from_code(state),
            procedure_result,
            trajectory_done,
        };
        let data = hb.emit();
        let s = |name| signal(dbc, id(node, Cmd::Heartbeat), name);
        prop_assert_eq!(raw(s("Axis_Error"), &data), u64::from(axis_error));
        prop_assert_eq!(raw(s("Axis_State"), &data), u64::from(state));
        prop_assert_eq!(raw(s("Procedure_Result"), &data), u64::from(procedure_result));
        prop_assert_eq!(raw(s("Trajectory_Done_Flag"), &data), u64::from(trajectory_done));
    }

    #[test]
    fn encoder_estimates_agree_bit_for_bit(node in node(), p in any::<u32>(), v in any::<u32>()) {
        let dbc = odrive_dbc();
        let e = EncoderEstimates { position_turns: f32::from_bits(p), velocity_turns_s: f32::from_bits(v) };
        let data = e.emit();
        let s = |name| signal(dbc, id(node, Cmd::GetEncoderEstimates), name);
        prop_assert_eq!(raw(s("Pos_Estimate"), &data), u64::from(p));
        prop_assert_eq!(raw(s("Vel_Estimate"), &data), u64::from(v));
    }

    #[test]
    fn input_torques_agree_bit_for_bit(node in node(), bits in any::<u32>()) {
        let torque = f32::from_bits(bits);
        prop_assume!(torque.is_finite());
        let data = odrive::input_torque(torque).unwrap();
        prop_assert_eq!(data.len(), Cmd::SetInputTorque.data_len());
        let s = signal(odrive_dbc(), id(node, Cmd::SetInputTorque), "Input_Torque");
        prop_assert_eq!(raw(s, &data), u64::from(bits));
    }
}

// ---------------------------------------------------------------------------------------------
// MIT mini-cheetah.

/// A scaled MIT field: its DBC name, width, and range from [`R`].
struct Field {
    name: &'static str,
    bits: u32,
    min: f64,
    max: f64,
}

impl Field {
    fn step(&self) -> f64 {
        (self.max - self.min) / f64::from((1u32 << self.bits) - 1)
    }
}

fn command_fields() -> [Field; 5] {
    let f = |name, bits, min: f32, max: f32| Field {
        name,
        bits,
        min: f64::from(min),
        max: f64::from(max),
    };
    [
        f("P_des", 16, -R.position_rad, R.position_rad),
        f("V_des", 12, -R.velocity_rad_s, R.velocity_rad_s),
        f("Kp", 12, 0.0, R.kp_max_nm_per_rad),
        f("Kd", 12, 0.0, R.kd_max_nm_s_per_rad),
        f("T_ff", 12, -R.torque_nm, R.torque_nm),
    ]
}

fn reply_fields() -> [Field; 3] {
    let [p, v, _, _, t] = command_fields();
    [
        Field {
            name: "Position",
            ..p
        },
        Field {
            name: "Velocity",
            ..v
        },
        Field {
            name: "Torque",
            ..t
        },
    ]
}

fn reply_id(drive: u8) -> u16 {
    MIT_MASTER_BASE + u16::from(drive)
}

/// The codec computes in f32: its values agree with the DBC's f64 to a few f32 ulps of the
/// field's largest magnitude.
fn f32_close(a: f64, b: f64, f: &Field) -> bool {
    (a - b).abs() <= 4.0 * f64::from(f32::EPSILON) * f.min.abs().max(f.max.abs())
}

fn drive() -> impl Strategy<Value = u8> {
    prop::sample::select(NODES.to_vec())
}

#[test]
fn mit_messages_have_the_codec_identifiers_and_lengths() {
    let dbc = mit_dbc();
    assert_eq!(dbc.messages.len(), 2 * NODES.len());
    for drive in NODES {
        let command = message(dbc, u16::from(drive));
        assert_eq!(command.name, format!("Drive{drive}_Command"));
        assert_eq!(command.size, mit::COMMAND_LEN as u64);
        assert_eq!(command.transmitter.as_deref(), Some("Master"));
        let reply = message(dbc, reply_id(drive));
        assert_eq!(reply.name, format!("Drive{drive}_Reply"));
        // The 8-byte form; the 6-byte one is its first four signals.
        assert_eq!(reply.size, mit::REPLY_WITH_STATUS_LEN as u64);
        assert_eq!(reply.transmitter, Some(format!("MIT_Drive{drive}")));
        for s in command.signals.iter().chain(&reply.signals) {
            assert_eq!(s.byte_order, ByteOrder::BigEndian, "{}", s.name);
            let signed = s.name == "Temperature";
            let expected = if signed {
                can_dbc::ValueType::Signed
            } else {
                can_dbc::ValueType::Unsigned
            };
            assert_eq!(s.value_type, expected, "{}", s.name);
        }
        for name in ["Drive_ID", "Position", "Velocity", "Torque"] {
            let s = signal(dbc, reply_id(drive), name);
            assert!(
                bit_positions(s)
                    .iter()
                    .all(|&at| at < 8 * mit::REPLY_LEN as u64),
                "{name} must decode from a 6-byte reply"
            );
        }
        // Bytes 6 and 7, whole: the temperature and the error code.
        for (name, byte) in [("Temperature", 6u64), ("Error_Code", 7)] {
            let s = signal(dbc, reply_id(drive), name);
            let mut at = bit_positions(s);
            at.sort_unstable();
            assert_eq!(at, (8 * byte..8 * byte + 8).collect::<Vec<_>>(), "{name}");
            assert_eq!((s.factor, s.offset), (1.0, 0.0), "{name}");
        }
    }
}

#[test]
fn mit_factors_and_offsets_are_the_mini_cheetah_ranges() {
    let dbc = mit_dbc();
    let near = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0);
    for drive in NODES {
        let command = command_fields().map(|f| (u16::from(drive), f));
        let reply = reply_fields().map(|f| (reply_id(drive), f));
        for (id, f) in command.into_iter().chain(reply) {
            let s = signal(dbc, id, f.name);
            let what = format!("0x{id:03X}.{}", f.name);
            assert_eq!(s.size, u64::from(f.bits), "{what} width");
            assert!(
                near(s.factor, f.step()),
                "{what} factor {} vs {}",
                s.factor,
                f.step()
            );
            assert!(
                near(s.offset, f.min),
                "{what} offset {} vs {}",
                s.offset,
                f.min
            );
            assert!(near(numeric(&s.min), f.min), "{what} min");
            assert!(near(numeric(&s.max), f.max), "{what} max");
        }
        let id_signal = signal(dbc, reply_id(drive), "Drive_ID");
        assert_eq!(
            (id_signal.size, id_signal.factor, id_signal.offset),
            (8, 1.0, 0.0)
        );
    }
}

#[test]
fn mit_fields_sit_where_the_reference_firmware_puts_them() {
    // mit.rs's layout fixture: distinct nibbles in every field.
    let dbc = mit_dbc();
    let command = [0xAB, 0xCD, 0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC];
    let raws: Vec<u64> = command_fields()
        .iter()
        .map(|f| raw(signal(dbc, 2, f.name), &command))
        .collect();
    assert_eq!(raws, [0xABCD, 0x123, 0x456, 0x789, 0xABC]);
    // mit.rs's reply fixture: id 1, p 0x8000, v 0x800, t 0x7FF.
    let reply = [0x01, 0x80, 0x00, 0x80, 0x07, 0xFF];
    let raws: Vec<u64> = ["Drive_ID", "Position", "Velocity", "Torque"]
        .iter()
        .map(|name| raw(signal(dbc, reply_id(2), name), &reply))
        .collect();
    assert_eq!(raws, [0x01, 0x8000, 0x800, 0x7FF]);
    // mit.rs's 8-byte fixture: id 7, p 0x4000, v 0xC00, t 0x3FF, then −30 °C and error code 3.
    let long = [0x07, 0x40, 0x00, 0xC0, 0x03, 0xFF, 0xE2, 0x03];
    let raws: Vec<u64> = ["Drive_ID", "Position", "Velocity", "Torque", "Error_Code"]
        .iter()
        .map(|name| raw(signal(dbc, reply_id(2), name), &long))
        .collect();
    assert_eq!(raws, [0x07, 0x4000, 0xC00, 0x3FF, 3]);
    let temperature = physical(signal(dbc, reply_id(2), "Temperature"), &long);
    assert!((temperature + 30.0).abs() < 1e-12, "{temperature}");
    // The special commands: every field at its top but the torque's last nibble.
    for (data, code) in [
        (mit::ENTER_MOTOR_MODE, 0xFFC),
        (mit::EXIT_MOTOR_MODE, 0xFFD),
        (mit::SET_ZERO, 0xFFE),
    ] {
        assert_eq!(raw(signal(dbc, 2, "T_ff"), &data), code);
        assert_eq!(raw(signal(dbc, 2, "P_des"), &data), 0xFFFF);
    }
}

#[test]
fn mit_raw_ends_decode_to_the_range_ends() {
    let dbc = mit_dbc();
    for drive in NODES {
        for f in command_fields() {
            let s = signal(dbc, u16::from(drive), f.name);
            assert!((physical(s, &[0; 8]) - f.min).abs() < 1e-9, "{}", f.name);
            assert!((physical(s, &[0xFF; 8]) - f.max).abs() < 1e-9, "{}", f.name);
        }
        for f in reply_fields() {
            let s = signal(dbc, reply_id(drive), f.name);
            assert!((physical(s, &[0; 6]) - f.min).abs() < 1e-9, "{}", f.name);
            assert!((physical(s, &[0xFF; 6]) - f.max).abs() < 1e-9, "{}", f.name);
        }
    }
}

proptest! {
    #[test]
    fn mit_commands_decode_within_one_step_of_what_was_sent(
        drive in drive(), p in -12.5f32..=12.5, v in -65.0f32..=65.0, kp in 0.0f32..=500.0,
        kd in 0.0f32..=5.0, t in -18.0f32..=18.0,
    ) {
        let dbc = mit_dbc();
        let sent = MitCommand {
            position_rad: p, velocity_rad_s: v, kp_nm_per_rad: kp, kd_nm_s_per_rad: kd, torque_nm: t,
        };
        let data = sent.emit(&R).unwrap();
        prop_assert_eq!(data.len(), mit::COMMAND_LEN);
        for (f, x) in command_fields().iter().zip([p, v, kp, kd, t]) {
            let got = physical(signal(dbc, u16::from(drive), f.name), &data);
            let below = f64::from(x) - got;
            // The encoder truncates: the value read is up to one step below what was sent
            // (f32 rounding on the way can put it a hair above).
            prop_assert!(
                (-0.01 * f.step()..=1.01 * f.step()).contains(&below),
                "{} sent {} read {} (step {})", f.name, x, got, f.step()
            );
        }
    }

    #[test]
    fn any_command_bytes_decode_as_the_codec_reads_them(drive in drive(), data in any::<[u8; 8]>()) {
        let dbc = mit_dbc();
        let codec = MitCommand::parse(&data, &R);
        let values = [
            codec.position_rad, codec.velocity_rad_s, codec.kp_nm_per_rad,
            codec.kd_nm_s_per_rad, codec.torque_nm,
        ];
        for (f, x) in command_fields().iter().zip(values) {
            let got = physical(signal(dbc, u16::from(drive), f.name), &data);
            prop_assert!(f32_close(got, f64::from(x), f), "{}: DBC {} codec {}", f.name, got, x);
        }
    }

    #[test]
    fn mit_replies_decode_within_one_step_of_the_drive_state(
        drive in drive(), id in any::<u8>(), p in -20.0f32..=20.0, v in -100.0f32..=100.0,
        t in -30.0f32..=30.0,
    ) {
        let dbc = mit_dbc();
        let data = MitReply { drive_id: id, position_rad: p, velocity_rad_s: v, torque_nm: t, status: None }.emit(&R);
        prop_assert_eq!(data.len(), mit::REPLY_LEN);
        prop_assert_eq!(raw(signal(dbc, reply_id(drive), "Drive_ID"), &data), u64::from(id));
        for (f, x) in reply_fields().iter().zip([p, v, t]) {
            // A drive clamps its state into the range before it encodes it.
            let x = f64::from(x).clamp(f.min, f.max);
            let got = physical(signal(dbc, reply_id(drive), f.name), &data);
            prop_assert!(
                (-0.01 * f.step()..=1.01 * f.step()).contains(&(x - got)),
                "{} state {} read {} (step {})", f.name, x, got, f.step()
            );
        }
    }

    #[test]
    fn any_reply_bytes_decode_as_the_codec_reads_them(
        drive in drive(), data in any::<[u8; 8]>(), long in any::<bool>(),
    ) {
        let dbc = mit_dbc();
        let data = if long { &data[..] } else { &data[..6] };
        let codec = MitReply::parse(data, &R).unwrap();
        if let Some(status) = codec.status {
            let temperature = physical(signal(dbc, reply_id(drive), "Temperature"), data);
            prop_assert!((temperature - f64::from(status.temperature_c)).abs() < 1e-12);
            prop_assert_eq!(raw(signal(dbc, reply_id(drive), "Error_Code"), data), u64::from(status.error_code));
        }
        prop_assert_eq!(codec.status.is_some(), long);
        prop_assert_eq!(raw(signal(dbc, reply_id(drive), "Drive_ID"), data), u64::from(codec.drive_id));
        for (f, x) in reply_fields().iter().zip([codec.position_rad, codec.velocity_rad_s, codec.torque_nm]) {
            let got = physical(signal(dbc, reply_id(drive), f.name), data);
            prop_assert!(f32_close(got, f64::from(x), f), "{}: DBC {} codec {}", f.name, got, x);
        }
    }
}
