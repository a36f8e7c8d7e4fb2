//! Any byte string: the reader returns Ok or a typed error, never panics or hangs; what it
//! reads also survives write → read.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(c) = markerspace::c3d::read(data) {
        let _ = c.summary();
        for i in 0..c.force_platforms.len() {
            let _ = c.force_platform_data(i);
        }
        if let Ok(bytes) = markerspace::c3d::write(&c) {
            let again = markerspace::c3d::read(&bytes).expect("a written file reads back");
            assert_eq!(again.points.labels, c.points.labels);
        }
    }
});
