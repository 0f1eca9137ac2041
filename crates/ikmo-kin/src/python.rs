//! The `ikmo._kin` extension module: thin pyo3 wrappers that release the GIL around each
//! kernel. Shapes arrive already batched (`[B, T, ...]`) from `ikmo.kin`, which also turns
//! torch tensors and other dtypes into float32 numpy arrays.

use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArray4, PyReadonlyArray1, PyReadonlyArray2,
    PyReadonlyArray3, PyReadonlyArray4, PyReadwriteArray3,
};
use pyo3::marker::Ungil;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::error::KinError;
use crate::guidance::{Controls, Descent, JointTargets, Objective};
use crate::process::ProcessOptions;
use crate::skeleton::Skeleton;

/// The `_kin` exception classes: one per [`KinError`] variant, all under one `KinError`
/// base (a `ValueError`), so Python can tell the kinds apart by class, never by message.
mod exc {
    use pyo3::create_exception;
    use pyo3::exceptions::PyValueError;

    create_exception!(
        ikmo._kin,
        KinError,
        PyValueError,
        "Bad input to an ikmo-kin kernel (a ValueError); base of the kernel's error classes."
    );
    create_exception!(
        ikmo._kin,
        KinShapeError,
        KinError,
        "An array has the wrong rank or size."
    );
    create_exception!(
        ikmo._kin,
        KinMismatchError,
        KinError,
        "Two arguments disagree on a shared dimension."
    );
    create_exception!(
        ikmo._kin,
        KinNonFiniteError,
        KinError,
        "A value the computation uses is NaN or infinite."
    );
    create_exception!(
        ikmo._kin,
        KinTooShortError,
        KinError,
        "A sequence has too few frames for the operation."
    );
    create_exception!(
        ikmo._kin,
        KinUnknownSkeletonError,
        KinError,
        "A skeleton name ikmo does not know."
    );
    create_exception!(
        ikmo._kin,
        KinDegenerateError,
        KinError,
        "The input is geometrically degenerate (for example coincident joints)."
    );
}

/// The Python exception of `err`: its variant's class, carrying the message.
fn to_py(err: KinError) -> PyErr {
    let msg = err.to_string();
    match err {
        KinError::Shape { .. } => exc::KinShapeError::new_err(msg),
        KinError::Mismatch { .. } => exc::KinMismatchError::new_err(msg),
        KinError::NonFinite { .. } => exc::KinNonFiniteError::new_err(msg),
        KinError::TooShort { .. } => exc::KinTooShortError::new_err(msg),
        KinError::UnknownSkeleton(_) => exc::KinUnknownSkeletonError::new_err(msg),
        KinError::Degenerate { .. } => exc::KinDegenerateError::new_err(msg),
    }
}

fn skeleton(name: &str) -> PyResult<&'static Skeleton> {
    Skeleton::from_name(name).map_err(to_py)
}

/// Runs `kernel` with the GIL released, its error as the matching Python exception.
fn released<T: Send>(
    py: Python<'_>,
    kernel: impl Ungil + FnOnce() -> crate::Result<T>,
) -> PyResult<T> {
    py.detach(kernel).map_err(to_py)
}

/// Optional joint targets of the bindings: `(target [B, T, J, 3], mask [B, T, J])`.
type PathArrays<'py> = Option<(PyReadonlyArray4<'py, f32>, PyReadonlyArray3<'py, bool>)>;

fn joint_targets<'a>(paths: &'a PathArrays<'_>) -> Option<JointTargets<'a>> {
    paths.as_ref().map(|(target, mask)| JointTargets {
        target: target.as_array(),
        mask: mask.as_array(),
    })
}

/// A target array and its mask, both given or both left out.
fn paired<'py>(
    name: &str,
    target: Option<PyReadonlyArray4<'py, f32>>,
    mask: Option<PyReadonlyArray3<'py, bool>>,
) -> PyResult<PathArrays<'py>> {
    match (target, mask) {
        (Some(t), Some(m)) => Ok(Some((t, m))),
        (None, None) => Ok(None),
        _ => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{name} and {name}_mask: give both or neither"
        ))),
    }
}

/// The [`Controls`] of IKMo's objective over the bindings' numpy arguments.
fn controls<'a>(
    traj: &'a PyReadonlyArray3<'_, f32>,
    traj_mask: &'a PyReadonlyArray2<'_, bool>,
    pose: &'a PyReadonlyArray4<'_, f32>,
    pose_mask: &'a PyReadonlyArray2<'_, bool>,
    pose_joint_mask: &'a Option<PyReadonlyArray3<'_, bool>>,
    world: &'a PathArrays<'_>,
    body: &'a PathArrays<'_>,
) -> Controls<'a> {
    Controls {
        pose_joint_mask: pose_joint_mask.as_ref().map(|m| m.as_array()),
        world_paths: joint_targets(world),
        body_paths: joint_targets(body),
        ..Controls::new(
            traj.as_array(),
            traj_mask.as_array(),
            pose.as_array(),
            pose_mask.as_array(),
        )
    }
}

/// The [`Descent`] settings of the descend bindings.
fn descent<'a>(
    step: &'a PyReadonlyArray1<'_, f32>,
    precondition: Option<&'a PyReadonlyArray3<'_, f32>>,
    iters: usize,
    anneal: bool,
    smooth_frames: f32,
) -> Descent<'a> {
    Descent {
        step: step.as_array(),
        precondition: precondition.map(|p| p.as_array()),
        iters,
        anneal,
        smooth_frames,
    }
}

/// Skeleton facts as a dict of plain Python values (the one source of the skeleton tables).
#[pyfunction]
fn skeleton_table<'py>(py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyDict>> {
    let s = skeleton(name)?;
    let d = PyDict::new(py);
    d.set_item("name", s.name)?;
    d.set_item("joint_names", s.joint_names.to_vec())?;
    d.set_item(
        "parents",
        s.parents
            .iter()
            .map(|p| p.map_or(-1, |v| v as i64))
            .collect::<Vec<_>>(),
    )?;
    d.set_item("raw_offsets", s.raw_offsets.to_vec())?;
    d.set_item(
        "chains",
        s.chains.iter().map(|c| c.to_vec()).collect::<Vec<_>>(),
    )?;
    d.set_item("feet_left", s.feet_left.to_vec())?;
    d.set_item("feet_right", s.feet_right.to_vec())?;
    d.set_item("face_joints", s.face_joints.to_vec())?;
    d.set_item("lower_legs", s.lower_legs.to_vec())?;
    d.set_item("skating_feet", s.skating_feet.to_vec())?;
    d.set_item("units_per_metre", s.units_per_metre)?;
    d.set_item("fps", s.fps)?;
    d.set_item("max_frames", s.max_frames)?;
    d.set_item("feature_dim", s.layout().dim)?;
    d.set_item("position_dims", s.layout().position_dims())?;
    d.set_item("target_offsets", s.target_offsets.map(<[[f32; 3]]>::to_vec))?;
    d.set_item("contact_threshold", s.contact_threshold)?;
    Ok(d)
}

/// Features `[B, T, D]` → joints `[B, T, J, 3]`.
#[pyfunction]
fn recover_joints<'py>(
    py: Python<'py>,
    features: PyReadonlyArray3<'py, f32>,
    skeleton_name: &str,
) -> PyResult<Bound<'py, PyArray4<f32>>> {
    let skel = skeleton(skeleton_name)?;
    let view = features.as_array();
    Ok(released(py, || crate::recover::recover_joints(view, skel))?.into_pyarray(py))
}

/// Joints `[B, T, J, 3]` → features `[B, T-1, D]` and the normalised joints `[B, T, J, 3]`
/// they encode (both float64).
#[pyfunction]
#[pyo3(signature = (joints, skeleton_name, target_offsets=None, contact_threshold=None))]
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn features_from_joints<'py>(
    py: Python<'py>, joints: PyReadonlyArray4<'py, f32>, skeleton_name: &str,
    target_offsets: Option<PyReadonlyArray2<'py, f64>>, contact_threshold: Option<f64>,
) -> PyResult<FeaturesAndJoints<'py>> {
    let skel = skeleton(skeleton_name)?;
    let mut opts = ProcessOptions::for_skeleton(skel);
    if let Some(t) = target_offsets {
        let t = t.as_array();
        if t.shape() != [skel.n_joints(), 3] {
            return Err(to_py(KinError::Shape {
                arg: "target_offsets",
                expected: format!("[{}, 3]", skel.n_joints()),
                got: format!("{:?}", t.shape()),
            }));
        }
        opts.target_offsets = Some(t.outer_iter().map(|r| [r[0], r[1], r[2]]).collect());
    }
    if let Some(c) = contact_threshold {
        opts.contact_threshold = c;
    }
    let view = joints.as_array();
    let (feats, pos) = released(py, || {
        crate::process::features_and_positions(view, skel, &opts)
    })?;
    Ok((feats.into_pyarray(py), pos.into_pyarray(py)))
}

/// Align keyframe poses onto the trajectory or the generated root (`[B, T, J, 3]`).
#[pyfunction]
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn align_pose<'py>(
    py: Python<'py>, gen_joints: PyReadonlyArray4<'py, f32>, pose: PyReadonlyArray4<'py, f32>,
    pose_mask: PyReadonlyArray2<'py, bool>, traj: PyReadonlyArray3<'py, f32>,
    traj_mask: PyReadonlyArray2<'py, bool>,
) -> PyResult<Bound<'py, PyArray4<f32>>> {
    let (g, p, pm, t, tm) = (
        gen_joints.as_array(),
        pose.as_array(),
        pose_mask.as_array(),
        traj.as_array(),
        traj_mask.as_array(),
    );
    Ok(released(py, || crate::align::align_pose(g, p, pm, t, tm))?.into_pyarray(py))
}

/// Foot-skating ratio per sequence `[B]`.
#[pyfunction]
#[pyo3(signature = (joints, skeleton_name, lengths=None))]
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn skating_ratio<'py>(
    py: Python<'py>, joints: PyReadonlyArray4<'py, f32>, skeleton_name: &str,
    lengths: Option<Vec<usize>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let skel = skeleton(skeleton_name)?;
    let view = joints.as_array();
    let out = released(py, || {
        crate::metrics::skating_ratio(view, skel, lengths.as_deref())
    })?;
    Ok(out.into_pyarray(py))
}

/// A binding of a metric of generated joints against targets and a mask, computed with the
/// GIL released: one definition for every metric of that shape.
macro_rules! metric_binding {
    ($(#[$doc:meta])* $name:ident($target:ident, $mask:ident: $mask_array:ident) -> $out:ident) => {
        $(#[$doc])*
        #[pyfunction]
        fn $name<'py>(
            py: Python<'py>,
            joints: PyReadonlyArray4<'py, f32>,
            $target: PyReadonlyArray4<'py, f32>,
            $mask: $mask_array<'py, bool>,
            skeleton_name: &str,
        ) -> PyResult<Bound<'py, $out<f64>>> {
            let (j, t, m) = (joints.as_array(), $target.as_array(), $mask.as_array());
            metric(py, skeleton_name, |skel| crate::metrics::$name(j, t, m, skel))
        }
    };
}

metric_binding!(
    /// Control error rows `[B, 5]`.
    control_errors(hint, mask: PyReadonlyArray3) -> PyArray2
);
metric_binding!(
    /// Pose Dist per sequence `[B]`.
    pose_dist(poses, pose_mask: PyReadonlyArray2) -> PyArray1
);

/// A metric of the skeleton called `skeleton_name`, computed with the GIL released.
fn metric<'py, D: ndarray::Dimension>(
    py: Python<'py>,
    skeleton_name: &str,
    f: impl FnOnce(&'static Skeleton) -> crate::error::Result<ndarray::Array<f64, D>> + Send,
) -> PyResult<Bound<'py, numpy::PyArray<f64, D>>> {
    let skel = skeleton(skeleton_name)?;
    Ok(released(py, || f(skel))?.into_pyarray(py))
}

type FeaturesAndJoints<'py> = (Bound<'py, PyArray3<f64>>, Bound<'py, PyArray4<f64>>);
type LossAndGrad<'py> = (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray3<f32>>);
/// `(first [B], second [B])` loss terms.
type LossPair<'py> = (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>);

type GuidanceArrays<'py> = (
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray3<f32>>,
);

/// `(l_traj [B], l_pose [B], alpha [B], grad [B, T, D])` of the Motion Optimization loss.
/// `pose_joint_mask` (`[B, T, J]` bool, default all joints) picks the joints of each keyframe
/// that count; `world_path`/`body_path` (`[B, T, J, 3]`) with their masks (`[B, T, J]`) are
/// joint targets in the world and the body frame (see `guidance::Controls`).
#[pyfunction]
#[pyo3(signature = (z, mean, std, traj, traj_mask, pose, pose_mask, skeleton_name, pose_joint_mask=None, world_path=None, world_path_mask=None, body_path=None, body_path_mask=None))]
#[allow(clippy::too_many_arguments)]
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn guidance_loss_grad<'py>(
    py: Python<'py>, z: PyReadonlyArray3<'py, f32>, mean: PyReadonlyArray1<'py, f32>,
    std: PyReadonlyArray1<'py, f32>, traj: PyReadonlyArray3<'py, f32>,
    traj_mask: PyReadonlyArray2<'py, bool>, pose: PyReadonlyArray4<'py, f32>,
    pose_mask: PyReadonlyArray2<'py, bool>, skeleton_name: &str,
    pose_joint_mask: Option<PyReadonlyArray3<'py, bool>>,
    world_path: Option<PyReadonlyArray4<'py, f32>>, world_path_mask: Option<PyReadonlyArray3<'py, bool>>,
    body_path: Option<PyReadonlyArray4<'py, f32>>, body_path_mask: Option<PyReadonlyArray3<'py, bool>>,
) -> PyResult<GuidanceArrays<'py>> {
    let skel = skeleton(skeleton_name)?;
    let world = paired("world_path", world_path, world_path_mask)?;
    let body = paired("body_path", body_path, body_path_mask)?;
    let controls = controls(&traj, &traj_mask, &pose, &pose_mask, &pose_joint_mask, &world, &body);
    let (zv, mv, sv) = (z.as_array(), mean.as_array(), std.as_array());
    let out = released(py, || {
        crate::guidance::guidance_loss_grad(zv, mv, sv, &controls, skel)
    })?;
    Ok((
        out.l_traj.into_pyarray(py),
        out.l_pose.into_pyarray(py),
        out.alpha.into_pyarray(py),
        out.grad.into_pyarray(py),
    ))
}

/// `(loss [B], grad [B, T, D])` of OmniControl's joint-position guidance loss.
#[pyfunction]
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn joint_loss_grad<'py>(
    py: Python<'py>, z: PyReadonlyArray3<'py, f32>, mean: PyReadonlyArray1<'py, f32>,
    std: PyReadonlyArray1<'py, f32>, hint: PyReadonlyArray4<'py, f32>,
    mask: PyReadonlyArray3<'py, bool>, skeleton_name: &str,
) -> PyResult<LossAndGrad<'py>> {
    let skel = skeleton(skeleton_name)?;
    let (zv, mv, sv, hv, kv) = (
        z.as_array(),
        mean.as_array(),
        std.as_array(),
        hint.as_array(),
        mask.as_array(),
    );
    let (loss, grad) = released(py, || {
        crate::guidance::joint_loss_grad(zv, mv, sv, hv, kv, skel)
    })?;
    Ok((loss.into_pyarray(py), grad.into_pyarray(py)))
}

/// `iters` steps of gradient descent on `z` in place (see `guidance::descend`) toward IKMo's
/// objective; returns `(l_traj [B], l_pose [B])` at the last iterate evaluated.
/// `pose_joint_mask` and the joint paths as in `guidance_loss_grad`.
#[pyfunction]
#[pyo3(signature = (z, mean, std, traj, traj_mask, pose, pose_mask, skeleton_name, step, precondition, iters, anneal, smooth_frames=0.0, pose_joint_mask=None, world_path=None, world_path_mask=None, body_path=None, body_path_mask=None))]
#[allow(clippy::too_many_arguments)]
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn guidance_descend<'py>(
    py: Python<'py>, mut z: PyReadwriteArray3<'py, f32>, mean: PyReadonlyArray1<'py, f32>,
    std: PyReadonlyArray1<'py, f32>, traj: PyReadonlyArray3<'py, f32>,
    traj_mask: PyReadonlyArray2<'py, bool>, pose: PyReadonlyArray4<'py, f32>,
    pose_mask: PyReadonlyArray2<'py, bool>, skeleton_name: &str, step: PyReadonlyArray1<'py, f32>,
    precondition: Option<PyReadonlyArray3<'py, f32>>, iters: usize, anneal: bool,
    smooth_frames: f32, pose_joint_mask: Option<PyReadonlyArray3<'py, bool>>,
    world_path: Option<PyReadonlyArray4<'py, f32>>, world_path_mask: Option<PyReadonlyArray3<'py, bool>>,
    body_path: Option<PyReadonlyArray4<'py, f32>>, body_path_mask: Option<PyReadonlyArray3<'py, bool>>,
) -> PyResult<LossPair<'py>> {
    let skel = skeleton(skeleton_name)?;
    let world = paired("world_path", world_path, world_path_mask)?;
    let body = paired("body_path", body_path, body_path_mask)?;
    let controls = controls(&traj, &traj_mask, &pose, &pose_mask, &pose_joint_mask, &world, &body);
    let objective = Objective::Ikmo(controls);
    let descent = descent(&step, precondition.as_ref(), iters, anneal, smooth_frames);
    let (first, second) = run_descent(py, &mut z, &mean, &std, &objective, skel, &descent)?;
    Ok((first.into_pyarray(py), second.into_pyarray(py)))
}

/// Runs `guidance::descend` on `z` in place with the GIL released.
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn run_descent(
    py: Python<'_>, z: &mut PyReadwriteArray3<'_, f32>, mean: &PyReadonlyArray1<'_, f32>,
    std: &PyReadonlyArray1<'_, f32>, objective: &Objective, skel: &Skeleton, descent: &Descent,
) -> PyResult<(ndarray::Array1<f32>, ndarray::Array1<f32>)> {
    let (mv, sv) = (mean.as_array(), std.as_array());
    let zv = z.as_array_mut();
    released(py, || {
        crate::guidance::descend(zv, mv, sv, objective, skel, descent)
    })
}

/// `iters` steps of gradient descent on `z` in place toward OmniControl's joint objective;
/// returns the loss `[B]` at the last iterate evaluated.
#[pyfunction]
#[pyo3(signature = (z, mean, std, hint, mask, skeleton_name, step, iters, anneal, smooth_frames=0.0))]
#[allow(clippy::too_many_arguments)]
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn joint_descend<'py>(
    py: Python<'py>, mut z: PyReadwriteArray3<'py, f32>, mean: PyReadonlyArray1<'py, f32>,
    std: PyReadonlyArray1<'py, f32>, hint: PyReadonlyArray4<'py, f32>,
    mask: PyReadonlyArray3<'py, bool>, skeleton_name: &str, step: PyReadonlyArray1<'py, f32>,
    iters: usize, anneal: bool, smooth_frames: f32,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let skel = skeleton(skeleton_name)?;
    let objective = Objective::Joints {
        hint: hint.as_array(),
        mask: mask.as_array(),
    };
    let descent = descent(&step, None, iters, anneal, smooth_frames);
    let (loss, _) = run_descent(py, &mut z, &mean, &std, &objective, skel, &descent)?;
    Ok(loss.into_pyarray(py))
}

/// Foot planting's descent on `legs` `[B, T, S*L*3]` (metres) in place (see `plant::plant_descend`).
#[pyfunction]
#[pyo3(signature = (legs, planted, rest, movable, joints_per_leg, step, bone_weight, iters))]
#[allow(clippy::too_many_arguments)]
#[rustfmt::skip] // the parameter list packed: each binding must spell out its Python signature
fn plant_descend(
    py: Python<'_>, mut legs: PyReadwriteArray3<'_, f32>, planted: PyReadonlyArray3<'_, bool>,
    rest: PyReadonlyArray2<'_, f32>, movable: PyReadonlyArray2<'_, bool>, joints_per_leg: usize,
    step: f32, bone_weight: f32, iters: usize,
) -> PyResult<()> {
    let descent = crate::plant::PlantDescent { joints_per_leg, step, bone_weight, iters };
    let (pv, rv, mv) = (planted.as_array(), rest.as_array(), movable.as_array());
    let lv = legs.as_array_mut();
    released(py, || crate::plant::plant_descend(lv, pv, rv, mv, &descent))
}

/// Number of rayon worker threads the kernels use.
#[pyfunction]
fn num_threads() -> usize {
    rayon::current_num_threads()
}

#[pymodule]
fn _kin(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("KinError", py.get_type::<exc::KinError>())?;
    m.add("KinShapeError", py.get_type::<exc::KinShapeError>())?;
    m.add("KinMismatchError", py.get_type::<exc::KinMismatchError>())?;
    m.add("KinNonFiniteError", py.get_type::<exc::KinNonFiniteError>())?;
    m.add("KinTooShortError", py.get_type::<exc::KinTooShortError>())?;
    m.add(
        "KinUnknownSkeletonError",
        py.get_type::<exc::KinUnknownSkeletonError>(),
    )?;
    m.add(
        "KinDegenerateError",
        py.get_type::<exc::KinDegenerateError>(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(skeleton_table, m)?)?;
    m.add_function(wrap_pyfunction!(recover_joints, m)?)?;
    m.add_function(wrap_pyfunction!(features_from_joints, m)?)?;
    m.add_function(wrap_pyfunction!(align_pose, m)?)?;
    m.add_function(wrap_pyfunction!(skating_ratio, m)?)?;
    m.add_function(wrap_pyfunction!(control_errors, m)?)?;
    m.add_function(wrap_pyfunction!(pose_dist, m)?)?;
    m.add_function(wrap_pyfunction!(guidance_loss_grad, m)?)?;
    m.add_function(wrap_pyfunction!(joint_loss_grad, m)?)?;
    m.add_function(wrap_pyfunction!(guidance_descend, m)?)?;
    m.add_function(wrap_pyfunction!(joint_descend, m)?)?;
    m.add_function(wrap_pyfunction!(plant_descend, m)?)?;
    m.add_function(wrap_pyfunction!(num_threads, m)?)?;
    Ok(())
}
