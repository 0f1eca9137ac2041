//! Placeholder until the viewer issue lands: prints what it would show.
fn main() {
    eprintln!("ikmo-viewer: not built yet (see the viewer issue); skeletons known: humanml3d ({} joints), kit ({} joints)",
        ikmo_kin::HUMANML3D.n_joints(), ikmo_kin::KIT.n_joints());
    std::process::exit(2);
}
