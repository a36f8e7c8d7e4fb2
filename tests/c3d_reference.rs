//! Every shared real C3D file is read and matches what independent readers (ezc3d, py-c3d)
//! read from it: labels, rates, frame range, processor, storage, units, analog and force
//! platform counts, the coordinates of three frames to 1e-3 mm (or 1e-6 relative), validity,
//! and the number of valid frames per point.

mod common;

use markerspace::c3d::{self, Processor, Storage};
use serde_json::Value;

fn check(stem: &str, bytes: &[u8], r: &Value) -> Vec<String> {
    let mut bad = Vec::new();
    let c = match c3d::read(bytes) {
        Ok(c) => c,
        Err(e) => return vec![format!("read failed: {e}")],
    };
    let p = &c.points;
    let mut eq = |what: &str, got: String, want: String| {
        if got != want {
            bad.push(format!("{what}: got {got}, want {want}"));
        }
    };
    let want_proc = match r["processor_type"].as_str().unwrap() {
        "Intel" => Processor::Intel,
        "DEC" => Processor::Dec,
        "MIPS" => Processor::Mips,
        other => panic!("{stem}: unknown processor {other}"),
    };
    eq(
        "processor",
        format!("{:?}", c.processor),
        format!("{want_proc:?}"),
    );
    let want_storage = if r["point_storage"] == "int16" {
        Storage::Int16
    } else {
        Storage::Float
    };
    eq(
        "storage",
        format!("{:?}", p.storage),
        format!("{want_storage:?}"),
    );
    eq(
        "rate",
        format!("{:.4}", p.rate),
        format!("{:.4}", r["point_rate"].as_f64().unwrap()),
    );
    eq(
        "scale",
        format!("{:.6}", p.scale),
        format!("{:.6}", r["point_scale"].as_f64().unwrap()),
    );
    eq(
        "units",
        p.units.clone(),
        r["point_units"]
            .as_str()
            .unwrap()
            .trim_matches(char::from(0))
            .trim()
            .to_string(),
    );
    eq(
        "first_frame",
        p.first_frame.to_string(),
        r["first_frame"].to_string(),
    );
    eq(
        "last_frame",
        p.last_frame().to_string(),
        r["last_frame"].to_string(),
    );
    eq("frames", p.frames.to_string(), r["n_frames"].to_string());
    let labels: Vec<String> = r["point_labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap().trim().to_string())
        .collect();
    eq("labels", format!("{:?}", p.labels), format!("{labels:?}"));
    eq(
        "analog rate",
        format!("{:.3}", c.analog.rate),
        format!("{:.3}", r["analog_rate"].as_f64().unwrap()),
    );
    eq(
        "analog channels",
        c.analog.count().to_string(),
        r["n_analog_channels"].to_string(),
    );
    let alabels: Vec<String> = r["analog_labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_str().unwrap().trim().to_string())
        .collect();
    eq(
        "analog labels",
        format!("{:?}", c.analog.labels),
        format!("{alabels:?}"),
    );
    eq(
        "analog samples",
        c.analog.samples().to_string(),
        (p.frames * c.analog.samples_per_frame).to_string(),
    );
    let fp_types: Vec<i64> = r["force_platform_types"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_i64().unwrap())
        .collect();
    let got_types: Vec<i64> = c.force_platforms.iter().map(|f| f.kind).collect();
    eq(
        "force platform types",
        format!("{got_types:?}"),
        format!("{fp_types:?}"),
    );
    eq(
        "force platforms",
        c.force_platforms.len().to_string(),
        r["force_platforms_used"].to_string(),
    );

    let mut worst = 0.0f64;
    let mut invalid_mismatch = 0;
    for f in r["frames"].as_array().unwrap() {
        let i = f["index"].as_u64().unwrap() as usize;
        for (j, xyz) in f["xyz"].as_array().unwrap().iter().enumerate() {
            match (p.get(i, j), xyz.as_array()) {
                (None, None) => {}
                (Some(got), Some(want)) => {
                    for k in 0..3 {
                        let w = want[k].as_f64().unwrap();
                        let err = (f64::from(got[k]) - w).abs();
                        if err > 1e-3 && err > 1e-6 * w.abs() {
                            worst = worst.max(err);
                        }
                    }
                }
                _ => invalid_mismatch += 1,
            }
        }
    }
    if worst > 0.0 {
        bad.push(format!("coordinates differ by up to {worst} {}", p.units));
    }
    if invalid_mismatch > 0 {
        bad.push(format!(
            "{invalid_mismatch} samples valid in one reader and invalid in the other"
        ));
    }
    let vf: Vec<usize> = r["valid_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let got_vf: Vec<usize> = (0..p.count()).map(|j| p.valid_frames(j)).collect();
    if got_vf != vf {
        bad.push(format!("valid_frames differ: got {got_vf:?}, want {vf:?}"));
    }
    bad
}

#[test]
fn every_shared_file_matches_the_independent_readers() {
    let files = common::shared_c3d_files();
    assert_eq!(files.len(), 25, "the shared folder holds 25 C3D files");
    let ref_dir = common::shared_dir().join("c3d/reference");
    let mut failures = Vec::new();
    for (stem, bytes) in &files {
        let r: Value =
            serde_json::from_slice(&std::fs::read(ref_dir.join(format!("{stem}.json"))).unwrap())
                .unwrap();
        for problem in check(stem, bytes, &r) {
            failures.push(format!("{stem}: {problem}"));
        }
    }
    assert!(
        failures.is_empty(),
        "{} problems:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn the_subjects_sex_is_read_from_a_gender_parameter() {
    let read = |name: &str| {
        let bytes = std::fs::read(common::shared_dir().join("c3d").join(name)).unwrap();
        markerspace::c3d::read(&bytes).unwrap().subject.sex
    };
    // eb015pi.c3d (the C3D foundation's sample) stores SUBJECT:GENDER = "f", described "M,F".
    assert_eq!(
        read("eb015pi.c3d"),
        Some(markerspace::model::deleva::Sex::Female)
    );
    // Vicon Nexus files keep no sex.
    assert_eq!(read("pig_gait.c3d"), None);
}
