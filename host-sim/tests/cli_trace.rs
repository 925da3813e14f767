//! The CSV trace: header names, round trip, and the reader's errors on bad files.

use footfall_hal::types::Topology;
use footfall_sim::trace::{Trace, TraceError, TraceReader, TraceRow, TraceWriter, header};

const FIVE_LINK_HEADER: &str = "t,x,z,hip_l,knee_l,hip_r,knee_r,\
x_dot,z_dot,hip_l_dot,knee_l_dot,hip_r_dot,knee_r_dot,\
tau_hip_l,tau_knee_l,tau_hip_r,tau_knee_r,contact_l,contact_r";
const THREE_LINK_HEADER: &str = "t,x,z,hip_l,hip_r,x_dot,z_dot,hip_l_dot,hip_r_dot,\
tau_hip_l,tau_hip_r,contact_l,contact_r";

/// Values that stress a decimal round trip: negative zero, subnormals, extremes, thirds.
fn awkward(k: usize) -> f64 {
    const VALUES: [f64; 8] = [
        -0.0,
        5e-324,
        f64::MAX,
        -1.0 / 3.0,
        0.1 + 0.2,
        1e-17,
        -123456.789e10,
        std::f64::consts::PI,
    ];
    VALUES[k % VALUES.len()] * if k >= VALUES.len() { -1.0 } else { 1.0 }
}

fn rows(dof: usize, topology: Topology, n: usize) -> Vec<TraceRow> {
    (0..n)
        .map(|k| {
            let mut torque_nm = [0.0; 4];
            for &j in topology.joints() {
                torque_nm[j.index()] = awkward(k + 3 * j.index());
            }
            TraceRow {
                t_s: k as f64 * 1e-3,
                q: (0..dof).map(|i| awkward(k + i)).collect(),
                qd: (0..dof).map(|i| awkward(k + 2 * i + 1)).collect(),
                torque_nm,
                contact: [k % 2 == 0, k % 3 == 0],
            }
        })
        .collect()
}

fn write(topology: Topology, rows: &[TraceRow]) -> String {
    let mut w = TraceWriter::new(Vec::new(), topology).unwrap();
    for r in rows {
        w.write_row(r).unwrap();
    }
    String::from_utf8(w.finish().unwrap()).unwrap()
}

#[test]
fn the_header_names_every_column_of_each_robot() {
    assert_eq!(header(Topology::HipsAndKnees).join(","), FIVE_LINK_HEADER);
    assert_eq!(header(Topology::HipsOnly).join(","), THREE_LINK_HEADER);
    let text = write(Topology::HipsOnly, &[]);
    assert_eq!(text.lines().next(), Some(THREE_LINK_HEADER));
}

#[test]
fn a_trace_reads_back_bit_identical_for_both_robots() {
    for (topology, dof) in [(Topology::HipsAndKnees, 6), (Topology::HipsOnly, 4)] {
        let written = rows(dof, topology, 40);
        let text = write(topology, &written);
        let trace = Trace::read(text.as_bytes()).unwrap();
        assert_eq!(trace.topology, topology);
        assert_eq!(trace.rows.len(), written.len());
        for (a, b) in trace.rows.iter().zip(&written) {
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(a.t_s.to_bits(), b.t_s.to_bits());
            assert_eq!(bits(&a.q), bits(&b.q));
            assert_eq!(bits(&a.qd), bits(&b.qd));
            assert_eq!(bits(&a.torque_nm), bits(&b.torque_nm));
            assert_eq!(a.contact, b.contact);
        }
    }
}

#[test]
fn columns_are_found_by_name_in_any_order() {
    // Reverse the column order and add a column this build does not know.
    let text = write(Topology::HipsOnly, &rows(4, Topology::HipsOnly, 5));
    let reordered: String = text
        .lines()
        .enumerate()
        .map(|(i, line)| {
            let mut fields: Vec<&str> = line.split(',').rev().collect();
            fields.push(if i == 0 { "phase" } else { "1.5" });
            fields.join(",") + "\n"
        })
        .collect();
    let a = Trace::read(text.as_bytes()).unwrap();
    let b = Trace::read(reordered.as_bytes()).unwrap();
    assert_eq!(a, b);
}

fn read_error(text: &str) -> TraceError {
    match Trace::read(text.as_bytes()) {
        Ok(t) => panic!("accepted {} rows", t.rows.len()),
        Err(e) => e,
    }
}

#[test]
fn a_missing_column_is_named() {
    let text = write(Topology::HipsAndKnees, &rows(6, Topology::HipsAndKnees, 2));
    let without = text.replacen("tau_knee_r", "tau_knee_rr", 1);
    let message = read_error(&without).to_string();
    assert!(message.contains("missing column `tau_knee_r`"), "{message}");
    assert!(message.contains("five-link"), "{message}");
    let message = read_error("x,z\n1,2\n").to_string();
    assert!(message.contains("missing column `t`"), "{message}");
}

#[test]
fn a_bad_number_is_reported_with_its_line_and_column() {
    let text = write(Topology::HipsOnly, &rows(4, Topology::HipsOnly, 4));
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    // Line 4 of the file (the third data row): break its `hip_r` field (column index 4).
    let mut fields: Vec<&str> = lines[3].split(',').collect();
    fields[4] = "0.1.2";
    lines[3] = fields.join(",");
    let message = read_error(&(lines.join("\n") + "\n")).to_string();
    assert!(message.contains("line 4"), "{message}");
    assert!(message.contains("`hip_r`"), "{message}");
    assert!(message.contains("0.1.2"), "{message}");
}

#[test]
fn a_bad_contact_flag_and_a_short_row_are_reported_with_their_line() {
    let text = write(Topology::HipsOnly, &rows(4, Topology::HipsOnly, 3));
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut fields: Vec<&str> = lines[2].split(',').collect();
    *fields.last_mut().unwrap() = "yes";
    lines[2] = fields.join(",");
    let message = read_error(&(lines.join("\n") + "\n")).to_string();
    assert!(
        message.contains("line 3") && message.contains("contact_r"),
        "{message}"
    );

    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[3] = "0.002,1,2".into();
    let message = read_error(&(lines.join("\n") + "\n")).to_string();
    assert!(message.contains("line 4"), "{message}");
    assert!(
        message.contains("3 fields") && message.contains("13"),
        "{message}"
    );
}

#[test]
fn empty_and_duplicate_headers_are_refused() {
    assert!(matches!(read_error(""), TraceError::Empty));
    let text = THREE_LINK_HEADER.replace("hip_r,x_dot", "hip_l,x_dot");
    assert!(matches!(read_error(&text), TraceError::DuplicateColumn(c) if c == "hip_l"));
}

#[test]
fn bytes_that_are_not_a_trace_give_an_error_not_a_panic() {
    // Every prefix of a valid trace, and some garbage: the reader must return, never panic.
    let text = write(Topology::HipsAndKnees, &rows(6, Topology::HipsAndKnees, 3));
    for end in 0..text.len() {
        let _ = Trace::read(&text.as_bytes()[..end]);
    }
    for garbage in [
        &b"\xff\xfe\x00t,x"[..],
        b"\"unterminated",
        b",,,,\n,,,,",
        b"t\n\n\n",
    ] {
        let _ = Trace::read(garbage);
    }
    let mut reader = TraceReader::new(FIVE_LINK_HEADER.as_bytes()).unwrap();
    assert_eq!(reader.topology(), Topology::HipsAndKnees);
    assert!(reader.next_row().unwrap().is_none());
}
