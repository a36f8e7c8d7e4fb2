//! write → read gives back what was read, for every shared real file and for a synthesised
//! capture with gaps, camera masks, analog channels and more than 255 labels.

mod common;

use markerspace::c3d::{self, Analog, C3d, Points, Storage};

fn assert_same(stem: &str, a: &C3d, b: &C3d) {
    let (p, q) = (&a.points, &b.points);
    assert_eq!(p.labels, q.labels, "{stem}: labels");
    assert_eq!(p.descriptions, q.descriptions, "{stem}: descriptions");
    assert_eq!(p.units, q.units, "{stem}: units");
    assert_eq!(p.rate as f32, q.rate as f32, "{stem}: rate");
    assert_eq!(p.first_frame, q.first_frame, "{stem}: first frame");
    assert_eq!(p.frames, q.frames, "{stem}: frames");
    assert_eq!(p.scale.abs(), q.scale.abs(), "{stem}: |scale|");
    assert_eq!(q.storage, Storage::Float, "{stem}: written as float");
    assert_eq!(p.x_screen, q.x_screen, "{stem}: X_SCREEN");
    assert_eq!(p.y_screen, q.y_screen, "{stem}: Y_SCREEN");
    for i in 0..p.xyz.len() {
        let valid = p.residual[i] >= 0.0;
        assert_eq!(
            valid,
            q.residual[i] >= 0.0,
            "{stem}: validity of sample {i}"
        );
        if valid {
            assert_eq!(p.xyz[i], q.xyz[i], "{stem}: sample {i}");
            assert_eq!(p.residual[i], q.residual[i], "{stem}: residual {i}");
            assert_eq!(p.cameras[i], q.cameras[i], "{stem}: cameras {i}");
        }
    }
    let (x, y) = (&a.analog, &b.analog);
    assert_eq!(x.labels, y.labels, "{stem}: analog labels");
    assert_eq!(x.units, y.units, "{stem}: analog units");
    assert_eq!(
        x.descriptions, y.descriptions,
        "{stem}: analog descriptions"
    );
    assert_eq!(x.rate as f32, y.rate as f32, "{stem}: analog rate");
    assert_eq!(
        x.samples_per_frame, y.samples_per_frame,
        "{stem}: analog samples per frame"
    );
    assert_eq!(x.values, y.values, "{stem}: analog values");
    assert_eq!(
        a.force_platforms, b.force_platforms,
        "{stem}: force platforms"
    );
    assert_eq!(a.events, b.events, "{stem}: events");
    assert_eq!(a.subject, b.subject, "{stem}: subject");
}

#[test]
fn every_shared_file_survives_write_then_read() {
    for (stem, bytes) in common::shared_c3d_files() {
        let a = c3d::read(&bytes).unwrap_or_else(|e| panic!("{stem}: {e}"));
        let written = c3d::write(&a).unwrap_or_else(|e| panic!("{stem}: write: {e}"));
        assert_eq!(written.len() % 512, 0, "{stem}: whole blocks");
        let b = c3d::read(&written).unwrap_or_else(|e| panic!("{stem}: reread: {e}"));
        assert_same(&stem, &a, &b);
        // Written once more, the bytes are identical: the writer is deterministic.
        assert_eq!(
            c3d::write(&b).unwrap(),
            written,
            "{stem}: second write differs"
        );
    }
}

/// A synthesised capture, as the project's demo and tests make them.
pub fn synthetic(points: usize, frames: usize, channels: usize, spf: usize) -> C3d {
    let n = points * frames;
    let mut xyz = Vec::with_capacity(n);
    let mut residual = Vec::with_capacity(n);
    let mut cameras = Vec::with_capacity(n);
    for f in 0..frames {
        for p in 0..points {
            let t = f as f32 / 100.0;
            xyz.push([
                p as f32 * 10.0 + t.sin() * 100.0,
                -(p as f32) - t,
                1000.0 + t.cos(),
            ]);
            let gap = (p + f) % 17 == 0;
            residual.push(if gap {
                -1.0
            } else {
                ((p + f) % 7) as f32 * 0.5
            });
            cameras.push(if gap { 0 } else { ((p * 3 + f) % 128) as u8 });
        }
    }
    let points = Points {
        labels: (0..points).map(|i| format!("M{i:03}")).collect(),
        descriptions: (0..points).map(|i| format!("marker {i}")).collect(),
        units: "mm".into(),
        scale: -0.5,
        storage: Storage::Float,
        rate: 120.0,
        first_frame: 7,
        frames,
        xyz,
        residual,
        cameras,
        x_screen: Some("+X".into()),
        y_screen: Some("+Z".into()),
    };
    let analog = Analog {
        labels: (0..channels).map(|c| format!("EMG{c}")).collect(),
        descriptions: vec![String::new(); channels],
        units: vec!["V".into(); channels],
        rate: 120.0 * spf as f64,
        samples_per_frame: spf,
        values: (0..frames * spf * channels)
            .map(|k| (k as f32 * 0.01).sin())
            .collect(),
    };
    C3d::new(points, analog)
}

#[test]
fn a_synthesised_capture_with_labels2_round_trips() {
    let a = synthetic(300, 40, 3, 10);
    let bytes = c3d::write(&a).unwrap();
    let b = c3d::read(&bytes).unwrap();
    assert_eq!(
        b.parameters
            .get("POINT", "LABELS2")
            .map(|p| p.strings().len()),
        Some(45)
    );
    assert_same("synthetic", &a, &b);
    assert!(b.warnings.is_empty(), "{:?}", b.warnings);
}

#[test]
fn more_than_65535_frames_use_trial_fields() {
    let a = synthetic(1, 70_000, 0, 0);
    let b = c3d::read(&c3d::write(&a).unwrap()).unwrap();
    assert_eq!(b.points.frames, 70_000);
    assert_eq!(b.points.last_frame(), 7 + 70_000 - 1);
    assert_same("long", &a, &b);
}
