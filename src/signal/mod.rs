//! Marker conditioning: validity and gap filling, zero-lag Butterworth filtering, derivatives,
//! C²-continuous interpolation between frames, label mapping and lab axes
//! (`../shared/design/METHOD.md` §1, §6).
