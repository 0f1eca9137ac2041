//! The `ikmo-viewer` binary end to end: bad files and options give an error message and exit
//! status 2 (never a panic), good ones give a PNG, a JSON summary, or a video.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ikmo-viewer"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

fn fixture(name: &str) -> String {
    common::crate_dir()
        .join("tests/fixtures")
        .join(name)
        .to_string_lossy()
        .into_owned()
}

fn tempdir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ikmo-viewer-cli-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Fails unless the run exited with `code` and an error naming `needle`, without a panic.
fn assert_error(o: &Output, code: i32, needle: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(code), "stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(err.contains(needle), "expected {needle:?} in: {err}");
}

#[test]
fn bad_inputs_exit_2_with_the_reason() {
    let dir = tempdir("bad");
    let out = dir.join("x.png");
    let out = out.to_str().unwrap();
    let garbage = dir.join("garbage.npz");
    std::fs::write(&garbage, b"definitely not a zip archive").unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["missing.npz".into()], "missing.npz: no such file"),
        (
            vec![garbage.to_string_lossy().into_owned()],
            "not a readable .npz",
        ),
        (vec![fixture("joints_24.npy")], "24 joints"),
        (vec![fixture("object.npy")], "never unpickles"),
        (vec![fixture("no_joints.npz")], "not an ikmo motion file"),
        (vec![fixture("bad_mask.npz")], "traj_mask"),
        (
            vec![fixture("joints22_f32.npy"), "--frames".into(), "99".into()],
            "--frames: frame 99 is out of range",
        ),
        (
            vec![fixture("joints22_f32.npy"), "--frames".into(), "a:b".into()],
            "--frames",
        ),
        (
            vec![fixture("joints22_f32.npy"), "--size".into(), "10x10".into()],
            "--size",
        ),
        (
            vec![fixture("joints22_f32.npy"), "--size".into(), "wide".into()],
            "--size",
        ),
        (
            vec![fixture("joints22_f32.npy"), "--view".into(), "30".into()],
            "--view",
        ),
        (
            vec![
                fixture("joints22_f32.npy"),
                "--skeleton".into(),
                "dog".into(),
            ],
            "unknown skeleton",
        ),
        (
            vec![
                fixture("joints22_f32.npy"),
                "--units-per-metre".into(),
                "0".into(),
            ],
            "--units-per-metre",
        ),
        (
            vec![
                fixture("joints22_f32.npy"),
                "--highlight".into(),
                "50".into(),
            ],
            "--highlight",
        ),
    ];
    for (inputs, needle) in cases {
        let mut args = vec!["render".to_string()];
        args.extend(inputs);
        args.extend(["-o".to_string(), out.to_string()]);
        let o = run(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_error(&o, 2, needle);
    }
    assert!(
        !Path::new(out).exists(),
        "a failed render left an output file"
    );
    // No output named at all.
    assert_error(
        &run(&["render", &fixture("joints22_f32.npy")]),
        2,
        "--output",
    );
}

#[test]
fn info_prints_json() {
    let o = run(&["info", &fixture("motion.npz")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    for needle in [
        "\"frames\": 7",
        "\"joints\": 22",
        "\"skeleton\": \"humanml3d\"",
        "\"keyframes\": [2, 5]",
        "\"trajectory_frames\": 4",
        "\u{e0} la fran\u{e7}aise",
    ] {
        assert!(text.contains(needle), "{needle} not in {text}");
    }
}

fn png_size(path: &Path) -> (u32, u32) {
    image::image_dimensions(path).unwrap()
}

#[test]
fn renders_png_from_each_format() {
    if std::env::var_os("IKMO_VIEWER_SKIP_GPU_TESTS").is_some() {
        return;
    }
    let dir = tempdir("ok");
    let bvh = dir.join("walk.bvh");
    std::fs::write(&bvh, BVH).unwrap();
    for (input, extra) in [
        (fixture("motion.npz"), vec!["--onion"]),
        (fixture("joints21_f64_mm.npy"), vec![]),
        (bvh.to_string_lossy().into_owned(), vec!["--frames", "0:2"]),
    ] {
        let out = dir.join("fig.png");
        let mut args = vec![
            "render",
            input.as_str(),
            "-o",
            out.to_str().unwrap(),
            "--size",
            "160x90",
        ];
        args.extend(extra);
        let o = run(&args);
        assert!(o.status.success(), "{input}: {}", stderr(&o));
        assert_eq!(png_size(&out), (160, 90));
        std::fs::remove_file(&out).unwrap();
    }
    // Side by side, into a folder that does not exist yet.
    let out = dir.join("new/sub/pair.png");
    let o = run(&[
        "render",
        &fixture("motion.npz"),
        &fixture("joints22_f32.npy"),
        "-o",
        out.to_str().unwrap(),
        "--size",
        "200x80",
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(png_size(&out), (200, 80));
    // Nothing but the output is left in the folder (the temporary file was renamed).
    let names: Vec<_> = std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("pair.png")]);
}

#[test]
fn video_through_ffmpeg() {
    if std::env::var_os("IKMO_VIEWER_SKIP_GPU_TESTS").is_some() {
        return;
    }
    let dir = tempdir("video");
    let out = dir.join("clip.mp4");
    let ffmpeg = Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    let o = run(&[
        "render",
        &fixture("motion.npz"),
        "--video",
        out.to_str().unwrap(),
        "--size",
        "160x96",
        "--onion",
        "-q",
    ]);
    if !ffmpeg {
        assert_error(&o, 1, "install ffmpeg");
        return;
    }
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&out).unwrap();
    assert!(bytes.len() > 500 && &bytes[4..8] == b"ftyp", "not an mp4");
    // Odd sizes cannot be H.264.
    assert_error(
        &run(&[
            "render",
            &fixture("motion.npz"),
            "--video",
            out.to_str().unwrap(),
            "--size",
            "161x96",
        ]),
        2,
        "even",
    );
    // A missing ffmpeg is a clear error, and leaves nothing behind.
    let missing = dir.join("missing.mp4");
    let o = bin()
        .args([
            "render",
            &fixture("motion.npz"),
            "--video",
            missing.to_str().unwrap(),
            "--size",
            "160x96",
        ])
        .env("IKMO_FFMPEG", "/nonexistent/ffmpeg")
        .output()
        .unwrap();
    assert_error(&o, 1, "install ffmpeg");
    assert!(!missing.exists());
}

const BVH: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 50 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0 30 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 15 0
      }
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg
    {
      OFFSET 0 -45 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -45 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.05
0 95 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
5 95 0 0 10 0 0 0 0 0 0 0 20 0 0 0 0 0
10 95 0 0 20 0 0 0 0 0 0 0 40 0 0 0 0 0
";
