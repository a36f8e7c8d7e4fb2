use sci_rs::signal::filter::design::{butter_dyn, DigitalFilter, FilterBandType, FilterOutputType};
use sci_rs::signal::filter::sosfiltfilt_dyn;
fn rel(a: &[f64], b: &[f64]) -> f64 { a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(1e-300)).fold(0.0, f64::max).max(if a.len()==b.len() {0.0} else {f64::INFINITY}) }
fn main() {
    let d: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(std::env::args().nth(1).unwrap_or_else(|| "../shared/reference/butterworth.json".into())).unwrap()).unwrap();
    for c in d["cases"].as_array().unwrap() {
        let v = |k: &str| c[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>();
        let (b, a, x, y) = (v("b"), v("a"), v("x"), v("filtfilt"));
        let n = c["order"].as_u64().unwrap() as usize; let fc = c["cutoff_hz"].as_f64().unwrap(); let fs = c["rate_hz"].as_f64().unwrap();
        let bw = butterworth::Filter::new(n, fs, butterworth::Cutoff::LowPass(fc)).map(|f| f.bidirectional(&x).map(|o| rel(&o, &y)));
        let ba = butter_dyn(n, vec![fc], Some(FilterBandType::Lowpass), Some(false), Some(FilterOutputType::Ba), Some(fs));
        let coef = if let DigitalFilter::Ba(f) = ba { rel(&f.b, &b).max(rel(&f.a, &a)) } else { f64::NAN };
        let sos = butter_dyn(n, vec![fc], Some(FilterBandType::Lowpass), Some(false), Some(FilterOutputType::Sos), Some(fs));
        let s = if let DigitalFilter::Sos(f) = sos { let o = sosfiltfilt_dyn(x.iter(), &f.sos); rel(&o, &y) } else { f64::NAN };
        println!("{:28} butterworth-crate filtfilt rel err {:?} | sci-rs coef rel err {:.1e}, sosfiltfilt rel err {:.1e}", c["name"].as_str().unwrap(), bw.map(|r| r.map(|e| format!("{e:.1e}"))), coef, s);
    }
}
