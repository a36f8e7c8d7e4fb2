//! Crafted bad input: every case gets a typed error naming the problem and where, never a
//! panic. Files are made with the writer, then damaged at known places.

use markerspace::c3d::{self, Analog, C3d, C3dError, Points, Storage};

fn small_file() -> Vec<u8> {
    let frames = 10;
    let n = 3;
    let points = Points {
        labels: vec!["LASI".into(), "RASI".into(), "SACR".into()],
        descriptions: vec![String::new(); n],
        units: "mm".into(),
        scale: -1.0,
        storage: Storage::Float,
        rate: 100.0,
        first_frame: 1,
        frames,
        xyz: (0..frames * n)
            .map(|i| [i as f32, 2.0 * i as f32, 1000.0])
            .collect(),
        residual: vec![1.0; frames * n],
        cameras: vec![3; frames * n],
        x_screen: None,
        y_screen: None,
    };
    let analog = Analog {
        labels: vec!["Fz1".into()],
        descriptions: vec![String::new()],
        units: vec!["N".into()],
        rate: 1000.0,
        samples_per_frame: 10,
        values: (0..100).map(|k| k as f32).collect(),
    };
    c3d::write(&C3d::new(points, analog)).unwrap()
}

/// Offset of the data of parameter `name` in group number `group` (the writer numbers POINT 1,
/// ANALOG 2), and of its record.
fn param_offsets(bytes: &[u8], group: u8, name: &str) -> (usize, usize) {
    let param_start = (usize::from(bytes[0]) - 1) * 512;
    let mut pos = param_start + 4;
    loop {
        let len = usize::from((bytes[pos] as i8).unsigned_abs());
        assert!(len > 0, "parameter {name} not found");
        let id = bytes[pos + 1];
        let ptr = i16::from_le_bytes([bytes[pos + 2 + len], bytes[pos + 3 + len]]) as usize;
        if id == group && &bytes[pos + 2..pos + 2 + len] == name.as_bytes() {
            let ndims = usize::from(bytes[pos + 5 + len]);
            return (pos, pos + 6 + len + ndims);
        }
        pos += 2 + len + ptr;
    }
}

fn put_f32(bytes: &mut [u8], at: usize, v: f32) {
    bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

fn err(bytes: &[u8]) -> C3dError {
    c3d::read(bytes).expect_err("the damaged file must be refused")
}

#[test]
fn the_undamaged_file_reads() {
    let c = c3d::read(&small_file()).unwrap();
    assert_eq!(c.points.labels, ["LASI", "RASI", "SACR"]);
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
}

#[test]
fn a_short_or_truncated_file_says_where_it_ends() {
    let b = small_file();
    assert!(matches!(
        err(&b[..100]),
        C3dError::Truncated { file_len: 100, .. }
    ));
    assert!(matches!(err(&[]), C3dError::NotC3d(_)));
    let cut = b.len() - 300;
    let e = err(&b[..cut]);
    let msg = e.to_string();
    assert!(
        msg.contains(&format!("the file ends at byte {cut}")),
        "{msg}"
    );
    assert!(msg.contains("data section"), "{msg}");
    // Cut inside the parameter section.
    let e = err(&b[..600]);
    assert!(matches!(e, C3dError::Truncated { .. }), "{e}");
}

#[test]
fn not_a_c3d_file() {
    let mut b = small_file();
    b[1] = 0;
    b[512 + 3] = 0;
    assert!(matches!(err(&b), C3dError::NotC3d(_)));
    let mut b = small_file();
    b[512 + 3] = 99; // processor byte
    let msg = err(&b).to_string();
    assert!(msg.contains("processor byte at offset 515 is 99"), "{msg}");
    let mut b = small_file();
    b[0] = 0;
    assert!(matches!(err(&b), C3dError::NotC3d(_)));
    let mut b = small_file();
    b[0] = 200; // parameter section past the end
    assert!(matches!(err(&b), C3dError::Truncated { .. }));
}

#[test]
fn wrong_parameter_block_counts_are_tolerated() {
    for count in [0u8, 1, 255] {
        let mut b = small_file();
        b[512 + 2] = count;
        let c = c3d::read(&b).unwrap_or_else(|e| panic!("block count {count}: {e}"));
        assert_eq!(c.points.count(), 3);
    }
}

#[test]
fn zero_nan_and_infinite_rates_and_scales_are_refused_by_name() {
    for bad in [0.0f32, -100.0, f32::NAN, f32::INFINITY] {
        let mut b = small_file();
        let (_, at) = param_offsets(&b, 1, "RATE");
        put_f32(&mut b, at, bad);
        let msg = err(&b).to_string();
        assert!(msg.starts_with("parameter POINT:RATE"), "{bad}: {msg}");
    }
    for bad in [0.0f32, f32::NAN] {
        let mut b = small_file();
        let (_, at) = param_offsets(&b, 1, "SCALE");
        put_f32(&mut b, at, bad);
        assert!(err(&b).to_string().starts_with("parameter POINT:SCALE"));
    }
}

#[test]
fn counts_that_disagree_with_the_data_are_refused() {
    // POINT:USED far larger than the labels and the data.
    let mut b = small_file();
    let (_, at) = param_offsets(&b, 1, "USED");
    b[at..at + 2].copy_from_slice(&30000i16.to_le_bytes());
    let msg = err(&b).to_string();
    assert!(msg.contains("POINT:USED says 30000 points"), "{msg}");
    // A data section past the end of the file: one frame more than stored.
    let mut b = small_file();
    let (_, at_frames) = param_offsets(&b, 1, "FRAMES");
    b[at_frames..at_frames + 2].copy_from_slice(&100i16.to_le_bytes());
    b[8..10].copy_from_slice(&100u16.to_le_bytes()); // header last frame
    let msg = err(&b).to_string();
    assert!(
        msg.contains("the file ends at byte") && msg.contains("100 frames"),
        "{msg}"
    );
    // Fewer labels than POINT:USED.
    let mut b = small_file();
    b[at..at + 2].copy_from_slice(&4i16.to_le_bytes());
    b[2..4].copy_from_slice(&4i16.to_le_bytes()); // header word 2 agrees
    let e = err(&b);
    assert!(e.to_string().contains("POINT:LABELS"), "{e}");
    // 65535 points (0xFFFF read unsigned) cannot fit either.
    let mut b = small_file();
    b[at..at + 2].copy_from_slice(&(-1i16).to_le_bytes());
    assert!(err(&b).to_string().contains("POINT:USED says 65535 points"));
}

#[test]
fn huge_dimensions_and_unknown_types_are_refused() {
    let mut b = small_file();
    let (rec, _) = param_offsets(&b, 1, "LABELS");
    let name_len = 6;
    // Dimensions [255, 255] of characters: more than the file holds.
    b[rec + 2 + name_len + 3] = 2;
    b[rec + 2 + name_len + 4] = 255;
    b[rec + 2 + name_len + 5] = 255;
    let e = err(&b);
    assert!(
        matches!(e, C3dError::Truncated { .. } | C3dError::Parameter { .. }),
        "{e}"
    );
    let mut b = small_file();
    b[rec + 2 + name_len + 2] = 3; // type code 3 does not exist
    let msg = err(&b).to_string();
    assert!(
        msg.contains("LABELS") && msg.contains("unknown data type 3"),
        "{msg}"
    );
}

#[test]
fn a_data_start_of_zero_is_refused() {
    let mut b = small_file();
    b[16..18].copy_from_slice(&0u16.to_le_bytes());
    let msg = err(&b).to_string();
    assert!(msg.contains("data section block number"), "{msg}");
}

#[test]
fn nan_coordinates_are_read_as_stored_with_a_warning() {
    let mut b = small_file();
    let data = (usize::from(u16::from_le_bytes([b[16], b[17]])) - 1) * 512;
    put_f32(&mut b, data, f32::NAN);
    let c = c3d::read(&b).unwrap();
    assert!(c.points.xyz[0][0].is_nan());
    assert!(
        c.warnings.iter().any(|w| w.contains("NaN")),
        "{:?}",
        c.warnings
    );
}

#[test]
fn analog_channels_without_a_sample_count_are_refused() {
    let mut b = small_file();
    b[4..6].copy_from_slice(&0u16.to_le_bytes()); // header word 3: 0 analog values per frame
    let (_, at) = param_offsets(&b, 2, "RATE");
    put_f32(&mut b, at, 0.0);
    let msg = err(&b).to_string();
    assert!(msg.contains("ANALOG:USED"), "{msg}");
}

#[test]
fn astronomical_counts_do_not_allocate() {
    // ANALOG:USED as a huge real, with no frames so that no data size bounds it: rename the
    // int16 ANALOG:USED away and the real ANALOG:RATE to USED.
    let mut b = small_file();
    let (used_rec, _) = param_offsets(&b, 2, "USED");
    b[used_rec + 2..used_rec + 6].copy_from_slice(b"XSED");
    let (rate_rec, rate_at) = param_offsets(&b, 2, "RATE");
    b[rate_rec + 2..rate_rec + 6].copy_from_slice(b"USED");
    put_f32(&mut b, rate_at, 1.0e18);
    b[8..10].copy_from_slice(&0u16.to_le_bytes()); // header last frame 0: no frames
    let e = err(&b);
    assert!(e.to_string().contains("at most 65535 channels"), "{e}");
}

#[test]
fn zero_length_strings_with_huge_counts_read_as_no_strings() {
    let mut b = small_file();
    let (rec, _) = param_offsets(&b, 1, "DESCRIPTIONS");
    let name_len = 12;
    // [0, 255] → nothing stored; the record keeps its pointer so the chain continues.
    b[rec + 2 + name_len + 4] = 0;
    let c = c3d::read(&b).unwrap();
    assert_eq!(c.points.descriptions, vec![String::new(); 3]);
}
