use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
struct Track;
static MAX_ALLOC: AtomicUsize = AtomicUsize::new(0);
unsafe impl GlobalAlloc for Track {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 { MAX_ALLOC.fetch_max(l.size(), Ordering::Relaxed); if l.size() > 1<<31 { return std::ptr::null_mut(); } System.alloc(l) }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) { System.dealloc(p, l) }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 { MAX_ALLOC.fetch_max(n, Ordering::Relaxed); if n > 1<<31 { return std::ptr::null_mut(); } System.realloc(p, l, n) }
}
#[global_allocator] static A: Track = Track;

fn main() {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "../shared/c3d".into());
    let dir = dir.as_str();
    let mut names: Vec<_> = std::fs::read_dir(dir).unwrap().filter_map(|e| { let p = e.unwrap().path(); (p.extension()? == "c3d").then(|| p) }).collect();
    names.sort();
    std::panic::set_hook(Box::new(|_| {}));
    let (mut ok_files, mut bad_files) = (0, 0);
    let (mut cases, mut panics, mut big) = (0u64, 0u64, 0u64);
    for p in &names {
        let stem = p.file_stem().unwrap().to_str().unwrap().to_string();
        let bytes = std::fs::read(p).unwrap();
        let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(format!("{dir}/reference/{stem}.json")).unwrap()).unwrap();
        let res = std::panic::catch_unwind(|| c3dio::C3d::from_bytes(&bytes));
        let mut problems = vec![];
        match res {
            Err(_) => problems.push("PANIC".to_string()),
            Ok(Err(e)) => problems.push(format!("error {e:?}")),
            Ok(Ok(c)) => {
                let labels: Vec<String> = c.points.labels.iter().map(|s| s.trim().to_string()).collect();
                let rl: Vec<String> = r["point_labels"].as_array().unwrap().iter().map(|s| s.as_str().unwrap().trim().to_string()).collect();
                if labels != rl { problems.push(format!("labels {} vs {}", labels.len(), rl.len())); }
                let nf = c.points.points.rows();
                if nf as u64 != r["n_frames"].as_u64().unwrap() { problems.push(format!("frames {nf} vs {}", r["n_frames"])); }
                if (c.points.frame_rate as f64 - r["point_rate"].as_f64().unwrap()).abs() > 1e-3 { problems.push(format!("rate {}", c.points.frame_rate)); }
                let mut maxd = 0f64; let mut vmis = 0;
                for f in r["frames"].as_array().unwrap() {
                    let i = f["index"].as_u64().unwrap() as usize;
                    if i >= nf { continue; }
                    for (j, xyz) in f["xyz"].as_array().unwrap().iter().enumerate() {
                        if j >= c.points.points.cols() { break; }
                        let mp = &c.points.points[(i, j)];
                        let inv = mp.residual < 0.0;
                        if xyz.is_null() != inv { vmis += 1; continue; }
                        if !xyz.is_null() { for k in 0..3 { maxd = maxd.max((mp.point[k] as f64 - xyz[k].as_f64().unwrap()).abs()); } }
                    }
                }
                if vmis > 0 { problems.push(format!("validity mismatches {vmis}")); }
                if maxd > 1e-3 { problems.push(format!("max coord diff {maxd:.4}")); }
                let vf: Vec<u64> = r["valid_frames"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
                let mut vfm = 0;
                for (j, want) in vf.iter().enumerate() { if j >= c.points.points.cols() { break; } let got = (0..nf).filter(|&i| c.points.points[(i, j)].residual >= 0.0).count() as u64; if got != *want { vfm += 1; } }
                if vfm > 0 { problems.push(format!("valid_frames differ for {vfm} points")); }
            }
        }
        if problems.is_empty() { ok_files += 1 } else { bad_files += 1 }
        println!("{stem:18} {}", if problems.is_empty() { "matches reference".to_string() } else { problems.join("; ") });
        // mutations
        let mut seed = 0x9E3779B97F4A7C15u64 ^ bytes.len() as u64;
        let mut rnd = || { seed ^= seed << 13; seed ^= seed >> 7; seed ^= seed << 17; seed };
        for k in 0..200 {
            let mut m = bytes.clone();
            match k % 3 {
                0 => { let n = (rnd() as usize) % m.len(); m.truncate(n); }
                1 => { for _ in 0..4 { let at = (rnd() as usize) % m.len().min(8192); m[at] = rnd() as u8; } }
                _ => { let at = (rnd() as usize) % m.len().min(8192); let from = (rnd() as usize) % m.len(); let len = 16.min(m.len()-from).min(m.len()-at); let s = m[from..from+len].to_vec(); m[at..at+len].copy_from_slice(&s); }
            }
            MAX_ALLOC.store(0, Ordering::Relaxed);
            cases += 1;
            if std::panic::catch_unwind(|| { let _ = c3dio::C3d::from_bytes(&m); }).is_err() { panics += 1; }
            if MAX_ALLOC.load(Ordering::Relaxed) > 16 * bytes.len().max(1 << 20) { big += 1; }
        }
    }
    println!("reference: {ok_files} files match, {bad_files} do not");
    println!("mutations: {cases} cases, {panics} panics, {big} allocations > 16x file size");
}
