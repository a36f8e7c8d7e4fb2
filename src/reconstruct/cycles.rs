//! Gait cycles from the trial's events: each side's strides from one foot strike to the
//! next of the same foot, with the foot off between, and curves normalised to 0–100 % of a
//! stride (the clinical gait plot's x axis).

use crate::c3d::Event;
use crate::reconstruct::ground::Contact;
use serde::Serialize;

/// A stride shorter than this (s) is not one: two strike events of a foot this close are a
/// double entry.
pub const MIN_STRIDE_S: f64 = 0.2;
/// A stride longer than this (s) is not one (the foot stood, or strikes are missing between).
pub const MAX_STRIDE_S: f64 = 5.0;
/// Points of a normalised cycle: 0, 1, …, 100 % of the stride.
pub const CYCLE_POINTS: usize = 101;

/// An event of the reconstructed span, on the output's time axis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialEvent {
    /// `left`, `right` or `general` (the file's context, lower case; others as given).
    pub side: String,
    /// What the file calls it (`Foot Strike`, `Foot Off`, …).
    pub label: String,
    /// `strike`, `off` or `other`: what [`gait_cycles`] reads it as.
    pub kind: &'static str,
    /// Seconds from the output's first frame.
    pub time_s: f64,
    /// The nearest frame (the file's numbering).
    pub frame: u32,
    /// `file` (the trial's EVENT group), `markers` (found by [`detect_gait_events`]) or
    /// `force plate` (a found one timed by a plate's load: [`time_by_plates`]).
    pub source: &'static str,
}

/// One stride of one foot: from its strike to its next (the file's events).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GaitCycle {
    /// `left` or `right`.
    pub side: String,
    /// The strike that starts it (s from the output's first frame).
    pub start_s: f64,
    /// The same foot's next strike, which ends it.
    pub end_s: f64,
    /// That foot's foot off between them, where the file has one.
    pub foot_off_s: Option<f64>,
    /// The foot off as a percentage of the stride.
    pub foot_off_percent: Option<f64>,
    /// The frames nearest its strikes (the file's numbering).
    pub frames: [u32; 2],
}

/// A label read as a foot strike or a foot off (Vicon's `Foot Strike` / `Foot Off`, and the
/// names other programs give them: heel strike, initial contact, toe off; any case, any
/// spacing).
pub fn event_kind(label: &str) -> &'static str {
    let n: String = label
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .map(|c| c.to_ascii_lowercase())
        .collect();
    match n.as_str() {
        "footstrike" | "heelstrike" | "initialcontact" | "footcontact" | "fs" | "hs" | "ic" => {
            "strike"
        }
        "footoff" | "toeoff" | "footlift" | "fo" | "to" => "off",
        _ => "other",
    }
}

/// The side an event's context names: `left`, `right`, `general`, or the context itself.
fn side_of(context: &str) -> String {
    match context.trim().to_ascii_lowercase().as_str() {
        "left" | "l" => "left".into(),
        "right" | "r" => "right".into(),
        "general" | "" => "general".into(),
        other => other.into(),
    }
}

/// The file's events within the reconstructed span `span_s` (first and last frame's times),
/// on the output's time axis, where the file's frame `origin_frame` is at t = 0 (the
/// trajectories' first) and frames are `rate` Hz apart. Event times count from the file's
/// frame 1 (as C3D's EVENT:TIMES do); events whose time is not finite, or outside the span
/// by more than half a frame, are left out. Sorted by time.
pub fn trial_events(
    events: &[Event],
    rate: f64,
    origin_frame: u32,
    span_s: (f64, f64),
) -> Vec<TrialEvent> {
    let (first, last) = span_s;
    if !(rate.is_finite() && rate > 0.0 && first.is_finite() && last >= first) {
        return Vec::new();
    }
    let t0 = (f64::from(origin_frame) - 1.0) / rate;
    let slack = 0.5 / rate;
    let mut out: Vec<TrialEvent> = events
        .iter()
        .filter(|e| e.time.is_finite())
        .map(|e| (e, e.time - t0))
        .filter(|&(_, t)| t >= first - slack && t <= last + slack)
        .map(|(e, t)| {
            let t = t.clamp(first, last);
            TrialEvent {
                side: side_of(&e.context),
                label: e.label.clone(),
                kind: event_kind(&e.label),
                time_s: t,
                frame: origin_frame + (t * rate).round() as u32,
                source: "file",
            }
        })
        .collect();
    out.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    out
}

/// A heel's forward excursion from the pelvis (its largest less its smallest, the 5th to
/// 95th percentiles) under this (m) is no walking: a gait's heel swings from some 0.3 m
/// behind the pelvis to as far ahead.
pub const MIN_HEEL_EXCURSION_M: f64 = 0.25;

/// Foot strikes and foot offs found from the model's heel and toe markers where the file has
/// no strike events, by Zeni, Richards & Higginson's rule (2008, Gait & Posture 27: 710–714):
/// a heel strike where the heel is farthest ahead of the pelvis (then timed by its landing),
/// a foot off where the toe is farthest behind it, along the pelvis' forward direction (from its posterior to its
/// anterior superior iliac spine markers, over the trial: overground and treadmill alike).
/// `marker_pos` per output frame (the first at `t_first` s), in the model's marker order;
/// `up` the lab's up direction. `None` where the model lacks those markers or the motion is
/// no walking: a heel's excursion under [`MIN_HEEL_EXCURSION_M`], fewer than two strikes of
/// a foot, strides outside [`MIN_STRIDE_S`]..[`MAX_STRIDE_S`] or more than 40 % from their
/// median, or the feet's strikes not alternating.
#[allow(clippy::too_many_arguments)]
pub fn detect_gait_events(
    marker: &dyn Fn(&str) -> Option<usize>,
    marker_pos: &[Vec<[f64; 3]>],
    rate: f64,
    t_first: f64,
    up: [f64; 3],
    origin_frame: u32,
) -> Option<Vec<TrialEvent>> {
    let frames = marker_pos.len();
    if frames < 3 || !(rate.is_finite() && rate > 0.0) {
        return None;
    }
    let m = |n: &str| marker(n);
    let (lasi, rasi, lpsi, rpsi) = (m("LASI")?, m("RASI")?, m("LPSI")?, m("RPSI")?);
    let v = |f: usize, k: usize| nalgebra::Vector3::from(marker_pos[f][k]);
    let up = nalgebra::Vector3::from(up).try_normalize(1e-9)?;
    let horizontal = |x: nalgebra::Vector3<f64>| x - up * up.dot(&x);
    let mut forward = nalgebra::Vector3::zeros();
    for f in 0..frames {
        forward += horizontal(v(f, lasi) + v(f, rasi) - v(f, lpsi) - v(f, rpsi));
    }
    let forward = forward.try_normalize(1e-9)?;
    let pelvis = |f: usize| (v(f, lasi) + v(f, rasi) + v(f, lpsi) + v(f, rpsi)) / 4.0;
    let along = |k: usize| -> Vec<f64> {
        (0..frames)
            .map(|f| (v(f, k) - pelvis(f)).dot(&forward))
            .collect()
    };
    let window = ((0.25 * rate).round() as usize).max(1);
    // Local extremes of `x` (maxima; minima of −x), each the extreme of ±window frames and
    // in the outer third of the excursion, never at the trial's first or last frame.
    let extremes = |x: &[f64]| -> Option<Vec<usize>> {
        let mut sorted: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
        if sorted.len() < frames {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let q = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
        let (lo, hi) = (q(0.05), q(0.95));
        if hi - lo < MIN_HEEL_EXCURSION_M {
            return None;
        }
        let level = hi - (hi - lo) / 3.0;
        Some(
            (1..frames - 1)
                .filter(|&f| x[f] >= level)
                .filter(|&f| {
                    let (a, b) = (f.saturating_sub(window), (f + window).min(frames - 1));
                    (a..=b).all(|g| x[g] < x[f] || (x[g] == x[f] && g >= f))
                })
                .collect(),
        )
    };
    let time = |f: usize| t_first + f as f64 / rate;
    let mut events = Vec::new();
    let mut strikes_by_side = Vec::new();
    // A heel is farthest ahead some 20-80 ms before it lands (the shared gait trials' marked
    // strikes against Zeni's): the strike is where its fall then has slowed to half its
    // fastest within the next 0.2 s (the foot's vertical velocity times the strike in
    // O'Connor et al. 2007 too); where it does not fall there, the farthest ahead.
    let landing = |h: &[f64], z: usize| -> usize {
        let vz = |f: usize| (h[(f + 1).min(frames - 1)] - h[f.saturating_sub(1)]) * rate / 2.0;
        let (a, b) = (z, (z + (0.2 * rate).round() as usize).min(frames - 1));
        let fastest = (a..=b)
            .min_by(|&i, &j| vz(i).total_cmp(&vz(j)))
            .unwrap_or(z);
        if vz(fastest) >= 0.0 {
            return z;
        }
        (fastest..=b)
            .find(|&f| vz(f) > 0.5 * vz(fastest))
            .unwrap_or(z)
    };
    for (side, heel, toe) in [("left", "LHEE", "LTOE"), ("right", "RHEE", "RTOE")] {
        let heel = m(heel)?;
        let height: Vec<f64> = (0..frames).map(|f| v(f, heel).dot(&up)).collect();
        let strikes: Vec<usize> = extremes(&along(heel))?
            .into_iter()
            .map(|z| landing(&height, z))
            .collect();
        let offs = extremes(&along(m(toe)?).iter().map(|x| -x).collect::<Vec<_>>())?;
        if strikes.len() < 2 {
            return None;
        }
        let strides: Vec<f64> = strikes
            .windows(2)
            .map(|w| (w[1] - w[0]) as f64 / rate)
            .collect();
        let mut sorted = strides.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        if !(MIN_STRIDE_S..=MAX_STRIDE_S).contains(&median)
            || strides.iter().any(|s| (s - median).abs() > 0.4 * median)
        {
            return None;
        }
        for (kind, label, at) in [
            ("strike", "Foot Strike", &strikes),
            ("off", "Foot Off", &offs),
        ] {
            for &f in at {
                events.push(TrialEvent {
                    side: side.into(),
                    label: label.into(),
                    kind,
                    time_s: time(f),
                    frame: origin_frame + (time(f) * rate).round() as u32,
                    source: "markers",
                });
            }
        }
        strikes_by_side.push(strikes);
    }
    // Walking alternates the feet: between two strikes of one foot, one of the other.
    let alternate = |a: &[usize], b: &[usize]| {
        a.windows(2)
            .all(|w| b.iter().filter(|&&f| f > w[0] && f < w[1]).count() == 1)
    };
    if !alternate(&strikes_by_side[0], &strikes_by_side[1])
        || !alternate(&strikes_by_side[1], &strikes_by_side[0])
    {
        return None;
    }
    events.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    Some(events)
}

/// How far (s) a strike or foot off found from the markers may lie from a plate's landing or
/// lift-off of the same foot to be timed by it (the markers' strikes come within 60 ms).
pub const PLATE_MATCH_S: f64 = 0.15;

/// Times the strikes and foot offs found from the markers ([`detect_gait_events`]) by the
/// force plates where a foot landed on or left one alone and within its outline
/// ([`Contact::strike_s`], [`Contact::off_s`]: where the recorded vertical force crosses
/// 20 N, at the analog rate), as Vicon Nexus's force-plate event detection does: the event
/// of that foot and kind within [`PLATE_MATCH_S`] takes the plate's time, its source
/// `force plate`; a plate event with none near (within the first or last quarter second,
/// where the markers' rule finds no extreme) is added if it lies in `span` (s, the
/// reconstructed frames). `events` sorted by time after.
pub fn time_by_plates(
    events: &mut Vec<TrialEvent>,
    contacts: &[Contact],
    rate: f64,
    origin_frame: u32,
    span: (f64, f64),
) {
    for (side, kind, label, t, _) in plate_events(contacts) {
        if t < span.0 || t > span.1 {
            continue;
        }
        let frame = origin_frame + (t * rate).round() as u32;
        let near = events
            .iter_mut()
            .filter(|e| e.kind == kind && e.side == side && e.source != "force plate")
            .filter(|e| (e.time_s - t).abs() <= PLATE_MATCH_S)
            .min_by(|a, b| (a.time_s - t).abs().total_cmp(&(b.time_s - t).abs()));
        match near {
            Some(e) => {
                e.time_s = t;
                e.frame = frame;
                e.source = "force plate";
            }
            None => events.push(TrialEvent {
                side: side.into(),
                label: label.into(),
                kind,
                time_s: t,
                frame,
                source: "force plate",
            }),
        }
    }
    events.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
}

/// The plates' strikes and foot offs: (side, kind, label, time (s), platform (1-based)) of
/// each contact that times them ([`Contact::strike_s`], [`Contact::off_s`]).
fn plate_events(
    contacts: &[Contact],
) -> Vec<(&'static str, &'static str, &'static str, f64, usize)> {
    let mut out = Vec::new();
    for c in contacts {
        let side = match c.body.rsplit('_').next() {
            Some("l") => "left",
            Some("r") => "right",
            _ => continue,
        };
        for (kind, label, at) in [
            ("strike", "Foot Strike", c.strike_s),
            ("off", "Foot Off", c.off_s),
        ] {
            if let Some(t) = at.filter(|t| t.is_finite()) {
                out.push((side, kind, label, t, c.platform));
            }
        }
    }
    out
}

/// The file's strikes and foot offs that a force plate times more than `tolerance_s` apart
/// (a mislabelled or misplaced event): each with the plate's time and the platform. A file
/// event with no plate event of its foot and kind within [`PLATE_MATCH_S`] is not compared.
pub fn disagreements_with_plates(
    events: &[TrialEvent],
    contacts: &[Contact],
    tolerance_s: f64,
) -> Vec<(TrialEvent, f64, usize)> {
    let plates = plate_events(contacts);
    events
        .iter()
        .filter(|e| e.source == "file")
        .filter_map(|e| {
            let (t, platform) = plates
                .iter()
                .filter(|p| p.0 == e.side && p.1 == e.kind)
                .map(|p| (p.3, p.4))
                .min_by(|a, b| (a.0 - e.time_s).abs().total_cmp(&(b.0 - e.time_s).abs()))?;
            let d = (t - e.time_s).abs();
            (d > tolerance_s && d <= PLATE_MATCH_S).then(|| (e.clone(), t, platform))
        })
        .collect()
}

/// Each side's strides ([`GaitCycle`]): consecutive strikes of the same foot between
/// [`MIN_STRIDE_S`] and [`MAX_STRIDE_S`] apart, with that foot's first foot off between
/// them; left ones first, then right, each by time.
pub fn gait_cycles(events: &[TrialEvent], rate: f64, origin_frame: u32) -> Vec<GaitCycle> {
    let mut out = Vec::new();
    for side in ["left", "right"] {
        let strikes: Vec<f64> = events
            .iter()
            .filter(|e| e.side == side && e.kind == "strike")
            .map(|e| e.time_s)
            .collect();
        for w in strikes.windows(2) {
            let (a, b) = (w[0], w[1]);
            if !(MIN_STRIDE_S..=MAX_STRIDE_S).contains(&(b - a)) {
                continue;
            }
            let off = events
                .iter()
                .find(|e| e.side == side && e.kind == "off" && e.time_s > a && e.time_s < b)
                .map(|e| e.time_s);
            let frame = |t: f64| origin_frame + (t * rate).round() as u32;
            out.push(GaitCycle {
                side: side.into(),
                start_s: a,
                end_s: b,
                foot_off_s: off,
                foot_off_percent: off.map(|o| 100.0 * (o - a) / (b - a)),
                frames: [frame(a), frame(b)],
            });
        }
    }
    out
}

/// A side's spatio-temporal gait parameters, the means over its strides, as Vicon's
/// ANALYSIS group names them ([`spatiotemporal`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GaitParameters {
    /// `left` or `right`.
    pub side: String,
    /// Strides averaged.
    pub strides: usize,
    /// Steps per minute (two a stride).
    pub cadence_steps_per_min: f64,
    /// Stride time (s).
    pub stride_time_s: f64,
    /// From the other foot's strike to this one's (s).
    pub step_time_s: f64,
    /// This foot's foot off (% of its stride).
    pub foot_off_percent: Option<f64>,
    /// The other foot's foot off in this stride (%).
    pub opposite_foot_off_percent: Option<f64>,
    /// The other foot's strike in this stride (%).
    pub opposite_foot_contact_percent: Option<f64>,
    /// This foot alone on the ground: from the other's foot off to its strike (s).
    pub single_support_s: Option<f64>,
    /// Both feet on the ground: from the strike to the other's foot off and from the other's
    /// strike to this foot off (s).
    pub double_support_s: Option<f64>,
    /// The heel's travel from strike to strike, along the ground (m); none on a treadmill
    /// (the pelvis moving under 0.1 m/s: the belt carries the stride).
    pub stride_length_m: Option<f64>,
    /// Along the walking direction, where the heel lands ahead of where the other landed
    /// before it (m).
    pub step_length_m: Option<f64>,
    /// Stride length over stride time (m/s).
    pub walking_speed_m_s: Option<f64>,
}

/// Each side's [`GaitParameters`] from its strides, the events (the other foot's strikes and
/// foot offs within each stride) and the heels' positions per output frame (the first at
/// `t_first` s, `rate` Hz); `up` the lab's up direction. Sides without a stride are left out.
pub fn spatiotemporal(
    cycles: &[GaitCycle],
    events: &[TrialEvent],
    heels: [&[[f64; 3]]; 2],
    t_first: f64,
    rate: f64,
    up: [f64; 3],
) -> Vec<GaitParameters> {
    let up = nalgebra::Vector3::from(up)
        .try_normalize(1e-9)
        .unwrap_or_else(nalgebra::Vector3::z);
    let ground = |x: [f64; 3]| {
        let v = nalgebra::Vector3::from(x);
        v - up * up.dot(&v)
    };
    let at = |heel: &[[f64; 3]], t: f64| -> Option<nalgebra::Vector3<f64>> {
        let f = ((t - t_first) * rate).round();
        (f >= 0.0 && (f as usize) < heel.len()).then(|| ground(heel[f as usize]))
    };
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let mut out = Vec::new();
    for (k, side) in ["left", "right"].into_iter().enumerate() {
        let other = if k == 0 { "right" } else { "left" };
        let mine: Vec<&GaitCycle> = cycles.iter().filter(|c| c.side == side).collect();
        if mine.is_empty() {
            continue;
        }
        let (heel, other_heel) = (heels[k], heels[1 - k]);
        let within = |c: &GaitCycle, kind: &str| {
            events
                .iter()
                .find(|e| {
                    e.side == other && e.kind == kind && e.time_s > c.start_s && e.time_s < c.end_s
                })
                .map(|e| e.time_s)
        };
        let (mut stride, mut step, mut off, mut opp_off, mut opp_on) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut single, mut double, mut length, mut step_length) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for c in &mine {
            let span = c.end_s - c.start_s;
            stride.push(span);
            let pct = |t: f64| 100.0 * (t - c.start_s) / span;
            off.extend(c.foot_off_percent);
            let (oo, oc) = (within(c, "off"), within(c, "strike"));
            opp_off.extend(oo.map(pct));
            opp_on.extend(oc.map(pct));
            if let Some(oc) = oc {
                step.push(c.end_s - oc);
            }
            if let (Some(oo), Some(oc)) = (oo, oc) {
                single.push(oc - oo);
                if let Some(fo) = c.foot_off_s {
                    double.push((oo - c.start_s) + (fo - oc));
                }
            }
            if let (Some(a), Some(b)) = (at(heel, c.start_s), at(heel, c.end_s)) {
                length.push((b - a).norm());
                // The step: where this heel lands at the stride's end ahead of where the
                // other landed before it (at its strike: by this one's the other heel has
                // risen), along the stride's direction.
                let o = oc.and_then(|oc| at(other_heel, oc));
                if let (Some(o), Some(d)) = (o, (b - a).try_normalize(1e-9)) {
                    step_length.push((b - o).dot(&d));
                }
            }
        }
        let stride_time = mean(&stride).unwrap_or(f64::NAN);
        // A treadmill: the heels travel with the belt; the pelvis stays.
        let moving = mean(&length).is_some_and(|l| l / stride_time >= 0.1);
        let stride_length = mean(&length).filter(|_| moving);
        out.push(GaitParameters {
            side: side.into(),
            strides: mine.len(),
            cadence_steps_per_min: 120.0 / stride_time,
            stride_time_s: stride_time,
            step_time_s: mean(&step).unwrap_or(f64::NAN),
            foot_off_percent: mean(&off),
            opposite_foot_off_percent: mean(&opp_off),
            opposite_foot_contact_percent: mean(&opp_on),
            single_support_s: mean(&single),
            double_support_s: mean(&double),
            stride_length_m: stride_length,
            step_length_m: mean(&step_length).filter(|_| moving),
            walking_speed_m_s: stride_length.map(|l| l / stride_time),
        });
    }
    out
}

/// `values` (one per frame at `rate` Hz, the first at `t_first` s) over `cycle`, at
/// [`CYCLE_POINTS`] evenly spaced percentages of it, linearly interpolated between frames
/// (NaN where a neighbouring frame is).
pub fn normalise_to_cycle(values: &[f64], t_first: f64, rate: f64, cycle: &GaitCycle) -> Vec<f64> {
    (0..CYCLE_POINTS)
        .map(|k| {
            let t = cycle.start_s + (cycle.end_s - cycle.start_s) * k as f64 / 100.0;
            let x = (t - t_first) * rate;
            if values.is_empty() || !x.is_finite() {
                return f64::NAN;
            }
            let x = x.clamp(0.0, (values.len() - 1) as f64);
            let i = (x.floor() as usize).min(values.len() - 1);
            let j = (i + 1).min(values.len() - 1);
            let s = x - i as f64;
            values[i] * (1.0 - s) + values[j] * s
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(context: &str, label: &str, time: f64) -> Event {
        Event {
            context: context.into(),
            label: label.into(),
            time,
            frame: 0,
            subject: String::new(),
            description: String::new(),
        }
    }

    /// A found strike within 0.15 s of a plate's landing of the same foot takes its time; a
    /// plate's lift-off with no found foot off near is added; the other foot's events, and a
    /// plate event outside the reconstructed span, are left as they are.
    #[test]
    fn the_plates_time_the_events_found_near_their_loads() {
        let found = |side: &str, kind: &'static str, t: f64| TrialEvent {
            side: side.into(),
            label: if kind == "strike" {
                "Foot Strike"
            } else {
                "Foot Off"
            }
            .into(),
            kind,
            time_s: t,
            frame: 1 + (t * 100.0).round() as u32,
            source: "markers",
        };
        let mut events = vec![
            found("left", "strike", 0.52),
            found("right", "strike", 1.03),
            found("left", "strike", 1.56),
        ];
        let contact = |body: &str, strike: Option<f64>, off: Option<f64>| Contact {
            platform: 1,
            body: body.into(),
            frames: [1, 2],
            peak_n: 700.0,
            cutoff_hz: None,
            strike_s: strike,
            off_s: off,
        };
        let contacts = [
            contact("calcaneus_l", Some(1.5734), Some(2.1861)),
            contact("calcaneus_r", None, Some(3.9)),
        ];
        time_by_plates(&mut events, &contacts, 100.0, 1, (0.0, 3.0));
        let got: Vec<(&str, &str, f64, u32, &str)> = events
            .iter()
            .map(|e| (e.side.as_str(), e.kind, e.time_s, e.frame, e.source))
            .collect();
        assert_eq!(
            got,
            [
                ("left", "strike", 0.52, 53, "markers"),
                ("right", "strike", 1.03, 104, "markers"),
                ("left", "strike", 1.5734, 158, "force plate"),
                ("left", "off", 2.1861, 220, "force plate"),
            ]
        );
    }

    #[test]
    fn labels_other_programs_use_are_read_as_strikes_and_offs() {
        for l in [
            "Foot Strike",
            "foot_strike",
            "Heel Strike",
            "IC",
            "Initial Contact",
        ] {
            assert_eq!(event_kind(l), "strike", "{l}");
        }
        for l in ["Foot Off", "Toe Off", "TO", "toe-off"] {
            assert_eq!(event_kind(l), "off", "{l}");
        }
        assert_eq!(event_kind("Event"), "other");
    }

    #[test]
    fn strides_run_from_a_strike_to_the_same_foot_s_next_with_its_foot_off() {
        // A file from frame 101 at 100 Hz (t = 0 there): its times count from frame 1, so
        // t = 0 is the file's 1.00 s; 300 frames, to 2.99 s.
        let ev = [
            event("Left", "Foot Strike", 1.10),
            event("Right", "Foot Off", 1.20),
            event("Right", "Foot Strike", 1.60),
            event("Left", "Foot Off", 1.75),
            event("Left", "Foot Strike", 2.10),
            event("Right", "Foot Off", 2.22),
            event("Left", "Foot Off", 2.74),
            event("Right", "Foot Strike", 2.62),
            event("Left", "Foot Strike", 3.12),
            // Outside the span, and a time that is no time.
            event("Left", "Foot Strike", 4.5),
            event("Left", "Foot Strike", f64::NAN),
            event("General", "Event", 1.5),
        ];
        let te = trial_events(&ev, 100.0, 101, (0.0, 2.99));
        assert_eq!(te.len(), 10);
        assert!(
            (te[0].time_s - 0.10).abs() < 1e-12 && te[0].frame == 111,
            "{:?}",
            te[0]
        );
        let c = gait_cycles(&te, 100.0, 101);
        let got: Vec<(&str, f64, f64, Option<f64>)> = c
            .iter()
            .map(|c| (c.side.as_str(), c.start_s, c.end_s, c.foot_off_percent))
            .collect();
        let near = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert_eq!(got.len(), 3, "{got:?}");
        assert!(got[0].0 == "left" && near(got[0].1, 0.10) && near(got[0].2, 1.10));
        assert!(near(got[0].3.unwrap(), 65.0), "{got:?}");
        assert!(got[1].0 == "left" && near(got[1].3.unwrap(), 100.0 * 0.64 / 1.02));
        assert!(got[2].0 == "right" && near(got[2].1, 0.60) && near(got[2].2, 1.62));
        assert!(near(got[2].3.unwrap(), 100.0 * 0.62 / 1.02), "{got:?}");
        assert_eq!(c[2].frames, [161, 263]);
    }

    #[test]
    fn a_double_entry_or_a_long_stand_is_no_stride() {
        let ev = [
            event("Right", "Foot Strike", 0.50),
            event("Right", "Foot Strike", 0.55),
            event("Right", "Foot Strike", 1.60),
            event("Right", "Foot Strike", 7.0),
        ];
        let te = trial_events(&ev, 100.0, 1, (0.0, 9.99));
        let c = gait_cycles(&te, 100.0, 1);
        assert_eq!(c.len(), 1, "{c:?}");
        assert!((c[0].start_s - 0.55).abs() < 1e-12 && c[0].foot_off_s.is_none());
        assert!(trial_events(&ev, f64::NAN, 1, (0.0, 9.99)).is_empty());
        assert!(trial_events(&ev, 100.0, 1, (1.0, 0.0)).is_empty());
        // A span that starts later leaves out the strides before it.
        let late = trial_events(&ev, 100.0, 1, (0.52, 9.99));
        assert_eq!(late.len(), 3);
    }

    #[test]
    fn a_curve_over_a_cycle_is_interpolated_at_each_percent() {
        // A ramp of one unit per frame at 100 Hz from 0.05 s: at p % of a stride from 0.10
        // to 1.10 s the value is the frame index there, 5 + p.
        let values: Vec<f64> = (0..300).map(|f| f as f64).collect();
        let c = GaitCycle {
            side: "left".into(),
            start_s: 0.10,
            end_s: 1.10,
            foot_off_s: None,
            foot_off_percent: None,
            frames: [11, 111],
        };
        let n = normalise_to_cycle(&values, 0.05, 100.0, &c);
        assert_eq!(n.len(), CYCLE_POINTS);
        for (p, v) in n.iter().enumerate() {
            assert!((v - (5.0 + p as f64)).abs() < 1e-9, "{p}: {v}");
        }
    }
}
