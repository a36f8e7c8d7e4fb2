//! The `markerspace` binary: `info`, `inspect` (text and JSON) and `markers` (CSV).

mod common;

use serde_json::Value;
use std::process::Command;

fn markerspace(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_markerspace"))
        .args(args)
        .output()
        .expect("run markerspace")
}

/// Run the CLI and require success (its stderr in the failure message).
fn markerspace_ok(args: &[&str]) -> std::process::Output {
    let out = markerspace(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn shared(name: &str) -> String {
    common::shared_dir()
        .join("c3d")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn inspect_json_has_the_documented_fields() {
    let out = markerspace_ok(&["inspect", &shared("pig_gait.c3d"), "--json"]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["point_rate"], 100.0);
    assert_eq!(j["first_frame"], 148);
    assert_eq!(j["last_frame"], 462);
    assert_eq!(j["frames"], 315);
    assert_eq!(j["labels"].as_array().unwrap().len(), 193);
    assert_eq!(j["labels"][0], "RFHD");
    assert_eq!(j["units"], "mm");
    assert_eq!(j["processor"], "intel");
    assert_eq!(j["analog_rate"], 1000.0);
    assert_eq!(j["analog_labels"][0], "Fx1");
    assert_eq!(j["force_platforms"]["count"], 2);
    assert_eq!(j["force_platforms"]["types"], serde_json::json!([2, 2]));
    // Their outlines in m: two 0.5 m × 0.5 m plates side by side on the floor.
    let corners = j["force_platforms"]["corners"].as_array().unwrap();
    assert_eq!(corners.len(), 2);
    for plate in corners {
        let c: Vec<[f64; 3]> = serde_json::from_value(plate.clone()).unwrap();
        let side =
            |a: usize, b: usize| ((c[a][0] - c[b][0]).powi(2) + (c[a][1] - c[b][1]).powi(2)).sqrt();
        assert!(
            (side(0, 1) - 0.498).abs() < 0.01 && (side(1, 2) - 0.498).abs() < 0.01,
            "{c:?}"
        );
        assert!(c.iter().all(|p| p[2].abs() < 1e-6), "{c:?}");
    }
    assert_eq!(j["events"].as_array().unwrap().len(), 12);
    assert_eq!(j["events"][0]["label"], "Foot Strike");
    assert_eq!(j["events"][0]["context"], "Right");
    assert_eq!(
        j["event_contexts"],
        serde_json::json!(["General", "Left", "Right"])
    );
    assert_eq!(j["subject"]["mass_kg"], 47.5);
    assert!((j["subject"]["height_m"].as_f64().unwrap() - 1.505).abs() < 1e-9);

    let dec = markerspace(&["inspect", &shared("eb015vi.c3d"), "--json"]);
    let j: Value = serde_json::from_slice(&dec.stdout).unwrap();
    assert_eq!(j["processor"], "dec");
    assert_eq!(
        j["labels"].as_array().unwrap().len(),
        26,
        "labels cut at POINT:USED"
    );
    let mips = markerspace(&["inspect", &shared("s02_sgi_real.c3d"), "--json"]);
    let j: Value = serde_json::from_slice(&mips.stdout).unwrap();
    assert_eq!(j["processor"], "mips");
}

/// `inspect --json`'s conditioning report of one marker's gaps.
fn gap_report<'a>(j: &'a Value, label: &str) -> &'a Value {
    j["gaps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|g| g["label"] == label)
        .unwrap_or_else(|| panic!("no gap report for {label}"))
}

#[test]
fn inspect_text_names_what_a_person_needs() {
    let out = markerspace(&["inspect", &shared("pig_gait.c3d")]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("193 at 100 Hz, frames 148–462 (315 frames"),
        "{text}"
    );
    assert!(text.contains("LFHD  (30 invalid frames)"), "{text}");
    assert!(text.contains("subject: BELT_C, 47.5 kg, 1.505 m"), "{text}");
    // Each point's description beside its label (fp_type4's labels say little, its
    // descriptions what the mapping reads); placeholders ("*", Plug-in Gait's "Unknown") not.
    let out = markerspace(&["inspect", &shared("fp_type4.c3d")]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("\n  H  \"Sacrum\"  (51 invalid frames)"),
        "{text}"
    );
    assert!(text.contains("\n  RF  \"Right thigh wand\"\n"), "{text}");
    assert!(
        text.contains("Plug-in Gait markers: 13 of 40 mapped"),
        "{text}"
    );
    // eb015's markers that leave their clusters are named before any reconstruction.
    let out = markerspace(&["inspect", &shared("eb015pi.c3d")]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("\nsamples far from where their cluster's other markers put them")
            && text.contains("RSK1 frame(s) 139–167 (up to 74 mm off, threshold 20 mm)"),
        "{text}"
    );
    for file in ["s02_pc_real.c3d", "gait_pig_dec.c3d"] {
        let out = markerspace(&["inspect", &shared(file)]);
        let text = String::from_utf8(out.stdout).unwrap();
        assert!(
            !text.contains("\"*\"") && !text.contains("\"Unknown\""),
            "{text}"
        );
        assert!(
            !text.contains("samples far from where their cluster"),
            "{text}"
        );
        // A trial of clusters alone says what the model will be scaled from.
        assert_eq!(
            text.contains("\ntechnical clusters: pelvis RPV1–RPV3, left thigh LTH1–LTH3,"),
            file.starts_with("s02"),
            "{text}"
        );
    }
    // fp_type3's RASI misses one frame while the sacrum and both trochanters stay rigid with
    // it: the gap is filled from them, and the text says so (JSON: `filled_from_neighbours`).
    let out = markerspace(&["inspect", &shared("fp_type3.c3d")]);
    let text = String::from_utf8(out.stdout).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("gaps filled from rigid neighbours: "))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(line.contains("RASI frames 413–413 (from "), "{line}");
    let out = markerspace(&["inspect", &shared("fp_type3.c3d"), "--json"]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rasi = gap_report(&j, "RASI");
    assert_eq!(rasi["filled_from_neighbours"][0]["len"], 1);
    assert_eq!(
        rasi["filled_from_neighbours"][0]["from"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
}

#[test]
fn markers_csv_is_in_millimetres_with_empty_cells_for_invalid_samples() {
    let dir = std::env::temp_dir().join(format!("markerspace-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // pitch_obp stores metres: the CSV must be in millimetres.
    let csv = dir.join("pitch.csv");
    markerspace_ok(&[
        "markers",
        &shared("pitch_obp.c3d"),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert_eq!(rows.len(), 1 + 592);
    let header: Vec<&str> = rows[0].split(',').collect();
    assert_eq!(&header[..5], &["frame", "time", "C7_x", "C7_y", "C7_z"]);
    assert_eq!(header.len(), 2 + 3 * 48);
    let reference: Value = serde_json::from_slice(
        &std::fs::read(common::shared_dir().join("c3d/reference/pitch_obp.json")).unwrap(),
    )
    .unwrap();
    let want = reference["frames"][0]["xyz"][0].as_array().unwrap();
    let first: Vec<&str> = rows[1].split(',').collect();
    assert_eq!(first[0], "1");
    assert_eq!(first[1], "0");
    for k in 0..3 {
        let got: f64 = first[2 + k].parse().unwrap();
        let w = want[k].as_f64().unwrap() * 1000.0;
        assert!((got - w).abs() < 1e-3, "C7 axis {k}: {got} vs {w} mm");
    }

    // pig_gait: LFHD is missing for 30 frames, which must be empty cells.
    let csv = dir.join("gait.csv");
    assert!(markerspace(&[
        "markers",
        &shared("pig_gait.c3d"),
        "--csv",
        csv.to_str().unwrap()
    ])
    .status
    .success());
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "LFHD_x").unwrap();
    let empty = lines.filter(|l| l.split(',').nth(col) == Some("")).count();
    assert_eq!(empty, 30);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_files_fail_with_a_message_not_a_panic() {
    let dir = std::env::temp_dir().join(format!("markerspace-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = std::fs::read(shared("eb015pi.c3d")).unwrap();
    let truncated = dir.join("truncated.c3d");
    std::fs::write(&truncated, &good[..3000]).unwrap();
    let out = markerspace(&["inspect", truncated.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("the file ends at byte 3000"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let out = markerspace(&["inspect", dir.join("missing.c3d").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn inspect_json_carries_the_conditioning_report() {
    let out = markerspace(&["inspect", &shared("pig_gait.c3d"), "--json"]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["up_axis"]["axis"], "+Z");
    assert_eq!(j["up_axis"]["source"], "screen");
    assert_eq!(j["up_axis"]["data"], "+Z");
    let lfhd = gap_report(&j, "LFHD");
    assert_eq!(
        lfhd["gaps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| g["len"].as_u64().unwrap())
            .sum::<u64>(),
        30
    );
    let mapped = j["mapping"]["mapped"].as_array().unwrap();
    assert!(mapped
        .iter()
        .any(|m| m["model"] == "LASI" && m["label"] == "LASI"));
    assert_eq!(j["filter"]["cutoff_hz"], 15.0);
    assert_eq!(j["filter"]["design_order"], 2);
    // Subject prefixes are stripped for mapping.
    let out = markerspace(&["inspect", &shared("gait_pig_dec.c3d"), "--json"]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    let mapped = j["mapping"]["mapped"].as_array().unwrap();
    assert!(
        mapped
            .iter()
            .any(|m| m["model"] == "RKNE" && m["label"] == "A22:RKNE"),
        "{mapped:?}"
    );
    // A user override of the up axis.
    let out = markerspace(&["inspect", &shared("pig_gait.c3d"), "--json", "--up", "-Y"]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["up_axis"]["axis"], "-Y");
    assert_eq!(j["up_axis"]["source"], "user");
    let bad = markerspace(&["inspect", &shared("pig_gait.c3d"), "--up", "W"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--up W"));
    // Winter's residual analysis per point: Vicon's processed markers carry hundredths of a
    // millimetre of noise, so they keep the 15 Hz ceiling.
    let out = markerspace(&[
        "inspect",
        &shared("pig_gait.c3d"),
        "--json",
        "--residual-analysis",
    ]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    let ra = j["residual_analysis"].as_array().unwrap();
    let lasi = ra.iter().find(|m| m["label"] == "LASI").unwrap();
    let noise = lasi["noise_mm"].as_f64().unwrap();
    assert!(noise > 0.0 && noise < 0.2, "LASI noise {noise} mm");
    assert_eq!(lasi["cutoff_hz"], 15.0);
    let text = markerspace_ok(&["inspect", &shared("pig_gait.c3d"), "--residual-analysis"]);
    assert!(
        String::from_utf8_lossy(&text.stdout).contains("residual analysis: cut-offs"),
        "{}",
        String::from_utf8_lossy(&text.stdout)
    );
}

#[test]
fn markers_filters_fills_and_converts_on_request() {
    let dir = std::env::temp_dir().join(format!("markerspace-cond-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("f.csv");
    markerspace_ok(&[
        "markers",
        &shared("pig_gait.c3d"),
        "--csv",
        csv.to_str().unwrap(),
        "--filter",
        "6",
        "--fill-gaps",
        "40",
        "--units",
        "m",
        "--with-state",
    ]);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&header[2..6], &["RFHD_x", "RFHD_y", "RFHD_z", "RFHD_state"]);
    let col = header.iter().position(|h| *h == "LFHD_state").unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // LFHD's 30 missing frames open the trial: no spline can fill them.
    assert_eq!(rows.iter().filter(|r| r[col].is_empty()).count(), 30);
    let z: f64 = rows[0][4].parse().unwrap();
    assert!((1.0..2.0).contains(&z), "metres: RFHD z = {z}");
    // Interior gaps are filled and flagged as the report says.
    let args = ["--fill-gaps", "40"];
    let out = markerspace(
        &[
            &["inspect", &shared("upper_limb_box.c3d"), "--json"][..],
            &args,
        ]
        .concat(),
    );
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    let with_fill = j["gaps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|g| !g["filled"].as_array().unwrap().is_empty())
        .expect("a filled gap");
    let label = with_fill["label"].as_str().unwrap();
    let expected: u64 = with_fill["filled"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["len"].as_u64().unwrap())
        .sum();
    let out = markerspace(
        &[
            &[
                "markers",
                &shared("upper_limb_box.c3d"),
                "--csv",
                csv.to_str().unwrap(),
                "--with-state",
            ][..],
            &args,
        ]
        .concat(),
    );
    assert!(out.status.success());
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == format!("{label}_state"))
        .unwrap();
    let filled = lines
        .filter(|l| l.split(',').nth(col) == Some("filled"))
        .count() as u64;
    assert_eq!(filled, expected, "{label}");

    let bad = markerspace(&[
        "markers",
        &shared("eb015pi.c3d"),
        "--csv",
        csv.to_str().unwrap(),
        "--filter",
        "30",
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("filter cut-off 30 Hz"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn mapping_overrides_win() {
    let out = markerspace(&[
        "inspect",
        &shared("pig_gait.c3d"),
        "--json",
        "--map",
        "SACR=T10",
        "--map",
        "LASI=nothere",
    ]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    let mapped = j["mapping"]["mapped"].as_array().unwrap();
    assert!(mapped
        .iter()
        .any(|m| m["model"] == "SACR" && m["label"] == "T10" && m["how"] == "override"));
    let warnings = j["mapping"]["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w.as_str().unwrap().contains("nothere")),
        "{warnings:?}"
    );
    let bad = markerspace(&["inspect", &shared("pig_gait.c3d"), "--map", "LASI"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected MARKER=LABEL"));
    // reconstruct and batch take the same overrides (scaling uses them too:
    // `mapping_overrides_reach_scaling` in tests/reconstruct.rs).
    for command in ["reconstruct", "batch"] {
        let bad = markerspace(&[command, &shared("pig_gait.c3d"), "--map", "LASI="]);
        assert!(
            String::from_utf8_lossy(&bad.stderr).contains("expected MARKER=LABEL"),
            "{command}: {}",
            String::from_utf8_lossy(&bad.stderr)
        );
    }
}

#[test]
fn reconstruct_and_batch_write_their_files_and_survive_a_bad_trial() {
    let dir = std::env::temp_dir().join(format!("markerspace-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    markerspace_ok(&[
        "synth",
        "--motion",
        "reach",
        "--out",
        &p("reach.c3d"),
        "--static-out",
        &p("reach_static.c3d"),
        "--noise-mm",
        "0.5",
    ]);
    // Files an earlier run left in the folder that this trial does not have (no force
    // platforms, no strides) are removed, not left to be taken for its own.
    std::fs::create_dir_all(dir.join("one")).unwrap();
    for f in ["grf.mot", "external_loads.xml", "gait_cycles.csv"] {
        std::fs::write(dir.join("one").join(f), "stale").unwrap();
    }
    // The trial's labels are exactly the model's marker names; --mass without --height.
    markerspace_ok(&[
        "reconstruct",
        &p("reach.c3d"),
        "--mass",
        "68",
        "--substeps",
        "2",
        "--threads",
        "2",
        "--out",
        &p("one"),
    ]);
    for (args, message) in [
        (["--threads", "0"], "--threads 0: expected at least 1"),
        (["--substeps", "0"], "--substeps 0: expected 1 to 64"),
        (
            ["--substeps", "100000"],
            "--substeps 100000: expected 1 to 64",
        ),
    ] {
        let bad = markerspace(&["reconstruct", &p("reach.c3d"), args[0], args[1]]);
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(!bad.status.success() && err.contains(message), "{err}");
    }
    for f in [
        "summary.json",
        "skeleton.json",
        "bodies.csv",
        "qpos.csv",
        "qvel.csv",
        "qacc.csv",
        "qfrc_applied.csv",
        "joint_angles.mot",
        "joint_velocities.mot",
        "joint_accelerations.mot",
        "joint_torques.sto",
        "joint_powers.sto",
        "results.c3d",
        "markers.trc",
        "model.xml",
    ] {
        assert!(dir.join("one").join(f).is_file(), "{f} missing");
    }
    for f in ["grf.mot", "external_loads.xml", "gait_cycles.csv"] {
        assert!(!dir.join("one").join(f).exists(), "{f} written or left");
    }
    let summary: Value =
        serde_json::from_slice(&std::fs::read(dir.join("one/summary.json")).unwrap()).unwrap();
    for key in [
        "frames",
        "duration_s",
        "wall_s",
        "realtime_factor",
        "rms_mm",
        "max_mm",
        "frames_over_20mm",
        "frames_over_40mm",
        "markers",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["mass_kg"], 68.0);
    assert!(summary["markers"]["LASI"]["level"].as_u64().is_some());
    assert_eq!(summary["settings"]["control"]["levels"][0]["kp"], 2500.0);
    assert_eq!(summary["settings"]["check_swaps"], true);
    // Per-level gains and the posture task's, recorded with the run; bad ones named.
    markerspace_ok(&[
        "reconstruct",
        &p("reach.c3d"),
        "--substeps",
        "2",
        "--gains",
        "3600, 1600:70",
        "--posture",
        "16",
        "--no-swap-check",
        "--cutoff",
        "12",
        "--fixed-cutoff",
        "--out",
        &p("gains"),
    ]);
    let s: Value =
        serde_json::from_slice(&std::fs::read(dir.join("gains/summary.json")).unwrap()).unwrap();
    let levels = &s["settings"]["control"]["levels"];
    assert_eq!(levels[0]["kp"], 3600.0);
    assert_eq!(levels[0]["kv"], 120.0);
    assert_eq!(levels[1]["kv"], 70.0);
    assert_eq!(s["settings"]["control"]["posture"]["kv"], 8.0);
    assert_eq!(s["settings"]["check_swaps"], false);
    // By default each marker's cut-off by residual analysis, at most 15 Hz; with
    // --fixed-cutoff every marker's is --cutoff.
    let filter = &summary["settings"]["condition"]["filter"];
    assert_eq!(filter["cutoff_hz"], 15.0);
    assert_eq!(filter["residual_analysis"], true);
    let c = summary["markers"]["LASI"]["cutoff_hz"].as_f64().unwrap();
    assert!((1.0..15.0).contains(&c), "LASI cut-off {c} Hz");
    let filter = &s["settings"]["condition"]["filter"];
    assert_eq!(filter["cutoff_hz"], 12.0);
    assert_eq!(filter["residual_analysis"], false);
    assert_eq!(s["markers"]["LASI"]["cutoff_hz"], 12.0);
    for (flag, bad, says) in [
        ("--gains", "0", "kp must be positive"),
        ("--gains", "900:x", "kv 'x'"),
        ("--gains", ",", "at least one"),
        (
            "--cutoff",
            "-3",
            "--cutoff -3: expected a positive frequency",
        ),
        (
            "--cutoff",
            "70",
            "filter cut-off 70 Hz: must be above 0 and below the Nyquist",
        ),
        (
            "--cutoff",
            "1e-9",
            "filter cut-off 0.000000001 Hz: below 0.1 Hz",
        ),
    ] {
        // One fixed cut-off: residual analysis would lower a ceiling above the Nyquist
        // frequency instead (with a note).
        let out = markerspace(&[
            "reconstruct",
            &p("reach.c3d"),
            flag,
            bad,
            "--fixed-cutoff",
            "--out",
            &p("bad"),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(says),
            "{flag} {bad}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    let qpos = std::fs::read_to_string(dir.join("one/qpos.csv")).unwrap();
    assert!(
        qpos.starts_with("time,pelvis_0,pelvis_1,pelvis_2,pelvis_3"),
        "{}",
        &qpos[..60]
    );
    // Batch: the folder's static trial is used; a damaged file fails alone.
    std::fs::write(dir.join("broken.c3d"), b"not a c3d file at all").unwrap();
    let out = markerspace_ok(&[
        "batch",
        &dir.to_string_lossy(),
        "--substeps",
        "2",
        "--out",
        &p("batch"),
        "--threads",
        "2",
    ]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("reach.c3d") && table.contains(" ok"),
        "{table}"
    );
    // Its row names its worst marker and its segment with the highest rigid floor, as its
    // summary has them.
    let summary: Value =
        serde_json::from_slice(&std::fs::read(dir.join("batch/reach/summary.json")).unwrap())
            .unwrap();
    let row = table.lines().find(|l| l.starts_with("reach.c3d")).unwrap();
    let floor = &summary["rigid_floor"][0];
    assert!(
        row.contains(&format!(
            "{} {:.1}",
            floor["body"].as_str().unwrap(),
            floor["rms_mm"].as_f64().unwrap()
        )),
        "{row}"
    );
    let worst = summary["markers"]
        .as_object()
        .unwrap()
        .iter()
        .max_by(|a, b| {
            a.1["max_mm"]
                .as_f64()
                .unwrap()
                .total_cmp(&b.1["max_mm"].as_f64().unwrap())
        })
        .unwrap();
    assert!(row.contains(&format!("{} ", worst.0)), "{row}");
    assert!(
        table.contains("broken.c3d") && table.contains("not a C3D file"),
        "{table}"
    );
    assert!(dir.join("batch/reach/summary.json").is_file());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_prints_real_time_factors_and_the_step_breakdown() {
    let out = markerspace_ok(&["bench", "--duration", "1", "--repeat", "2", "--json"]);
    let j: Value = serde_json::from_slice(&out.stdout).unwrap();
    for row in j["throw"].as_array().unwrap() {
        assert!(row["realtime_factor"].as_f64().unwrap() > 0.0);
        assert!(row["wall_s"].as_f64().unwrap() > 0.0);
        for k in [
            "kinematics_us",
            "factor_us",
            "marker_bias_us",
            "control_us",
            "integration_us",
        ] {
            assert!(row["step_cost"][k].as_f64().unwrap() > 0.0, "{k}");
        }
    }
    assert!(j["control_step_us"]["fast"].as_f64().unwrap() > 0.0);
    assert!(j["control_step_us"]["dense_reference"].as_f64().unwrap() > 0.0);
    let bad = Command::new(env!("CARGO_BIN_EXE_markerspace"))
        .args(["bench", "--repeat", "0"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--repeat 0"));
}

/// Two subjects in one folder: each trial is scaled to the static trial whose name it shares
/// (the throw's subject is 1.70 m, the walker 1.75 m, each written into its static trial),
/// whether the folder is given or a pattern (as a shell that does not expand it passes it)
/// that matches the trials alone. A pattern that matches nothing, or is not one, is named.
#[test]
fn batch_pairs_each_trial_with_its_own_static_trial() {
    let dir = std::env::temp_dir().join(format!("markerspace-pair-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    for (motion, stem) in [("throw", "throw"), ("gait", "walk")] {
        markerspace_ok(&[
            "synth",
            "--motion",
            motion,
            "--out",
            &p(&format!("{stem}_trial.c3d")),
            "--static-out",
            &p(&format!("{stem}_static.c3d")),
        ]);
    }
    for (input, out) in [
        (dir.to_string_lossy().into_owned(), "batch"),
        (p("*_tr?al.c3d"), "pattern"),
    ] {
        markerspace_ok(&["batch", &input, "--substeps", "2", "--out", &p(out)]);
        for (stem, height) in [("throw", 1.70), ("walk", 1.75)] {
            let s: Value = serde_json::from_slice(
                &std::fs::read(dir.join(format!("{out}/{stem}_trial/summary.json"))).unwrap(),
            )
            .unwrap();
            assert_eq!(s["scaled_from"], "static", "{input}: {stem}");
            let h = s["height_m"].as_f64().unwrap();
            assert!((h - height).abs() < 1e-3, "{input}: {stem} scaled to {h} m");
            // The static trials are not reconstructed as trials.
            assert!(
                !dir.join(format!("{out}/{stem}_static")).exists(),
                "{input}"
            );
        }
    }
    for (pattern, says) in [
        ("*_run.c3d", "no .c3d file matches this pattern"),
        ("[_trial.c3d", "not a valid pattern"),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_markerspace"))
            .args(["batch", &p(pattern), "--out", &p("none")])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(says),
            "{pattern}: {err}"
        );
        assert!(err.contains(&p(pattern)), "{pattern}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `synth --hide LABELS@FROM-TO`: the markers are missing over that span (seconds, TO
/// excluded) and nowhere else; a bad label or span is refused, naming it.
#[test]
fn synth_hides_markers_over_a_span() {
    let dir = std::env::temp_dir().join(format!("markerspace-hide-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("hidden.c3d").to_string_lossy().into_owned();
    markerspace_ok(&[
        "synth",
        "--motion",
        "gait",
        "--out",
        &out,
        "--hide",
        "RHEE,RTOE@0.5-1",
    ]);
    let c = markerspace::c3d::read(&std::fs::read(&out).unwrap()).unwrap();
    let p = &c.points;
    let hidden = |label: &str| -> Vec<usize> {
        let k = p.index_of(label).unwrap();
        (0..p.frames)
            .filter(|&f| p.residual[f * p.count() + k] < 0.0)
            .collect()
    };
    // 0.5 s to 1 s at 120 Hz: frame indices 60 to 119.
    assert_eq!(hidden("RHEE"), (60..120).collect::<Vec<_>>());
    assert_eq!(hidden("RTOE"), (60..120).collect::<Vec<_>>());
    assert!(hidden("LHEE").is_empty());
    for (arg, message) in [
        ("FOO@0-1", "--hide FOO@0-1: no marker 'FOO' to hide"),
        (
            "RHEE@1-0.5",
            "--hide RHEE@1-0.5: expected FROM-TO in seconds",
        ),
        ("RHEE", "--hide RHEE: expected LABEL[,LABEL…]@FROM-TO"),
        ("RHEE@5-6", "--hide RHEE@5-6: frames"),
    ] {
        let bad = markerspace(&["synth", "--motion", "gait", "--out", &out, "--hide", arg]);
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(
            !bad.status.success() && err.contains(message),
            "{arg}: {err}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
