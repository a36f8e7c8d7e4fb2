//! Rigid-body algorithms on a `Model` with a preallocated `Data` workspace (Featherstone,
//! *Rigid Body Dynamics Algorithms*, 2008): forward kinematics, marker Jacobians and bias
//! accelerations, RNEA, CRBA with a sparse Cholesky factorisation, forward dynamics.
