//! Result files users expect: OpenSim `.mot`/`.sto`, `.trc`, CSV, the JSON summary and the
//! reconstruction bundle (`METHOD.md` §7).
