//! BVH (Biovision hierarchy) files: the hierarchy, the motion channels, and forward kinematics to
//! global joint positions. End sites become joints named `<parent>_end` so hands, feet and the
//! head keep their tips.

use std::path::Path;

use glam::{Affine3A, Quat, Vec3};

use crate::error::{Result, ViewerError};

/// A parsed BVH file, positions in the file's own units.
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    /// Joint names (end sites included).
    pub names: Vec<String>,
    /// Parent of each joint.
    pub parents: Vec<Option<usize>>,
    /// `[T * J]` global positions in file units.
    pub positions: Vec<Vec3>,
    /// Frame count.
    pub n_frames: usize,
    /// Seconds per frame.
    pub frame_time: f32,
    /// Which joints are end sites (they carry no channels).
    pub end_sites: Vec<bool>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Channel {
    Xpos,
    Ypos,
    Zpos,
    Xrot,
    Yrot,
    Zrot,
}

/// Deepest joint nesting accepted (real skeletons are under 30 deep); bounds the recursion.
const MAX_DEPTH: usize = 256;

struct Node {
    offset: Vec3,
    channels: Vec<Channel>,
    first_channel: usize,
}

struct Tokens<'a> {
    items: Vec<(usize, &'a str)>,
    pos: usize,
    path: &'a Path,
    depth: usize,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str, path: &'a Path) -> Self {
        let items = text
            .lines()
            .enumerate()
            .flat_map(|(i, line)| line.split_whitespace().map(move |t| (i + 1, t)))
            .collect();
        Self {
            items,
            pos: 0,
            path,
            depth: 0,
        }
    }

    fn line(&self) -> usize {
        self.items
            .get(self.pos.min(self.items.len().saturating_sub(1)))
            .map_or(0, |t| t.0)
    }

    fn err(&self, msg: impl std::fmt::Display) -> ViewerError {
        ViewerError::format(self.path, format!("line {}: {msg}", self.line()))
    }

    fn next(&mut self, what: &str) -> Result<&'a str> {
        let t = self.items.get(self.pos).map(|t| t.1).ok_or_else(|| {
            ViewerError::format(
                self.path,
                format!("unexpected end of file; expected {what}"),
            )
        })?;
        self.pos += 1;
        Ok(t)
    }

    fn peek(&self) -> Option<&'a str> {
        self.items.get(self.pos).map(|t| t.1)
    }

    fn expect(&mut self, word: &str) -> Result<()> {
        let t = self.next(word)?;
        if t.eq_ignore_ascii_case(word) {
            Ok(())
        } else {
            self.pos -= 1;
            Err(self.err(format!("expected {word:?}, found {t:?}")))
        }
    }

    fn number(&mut self, what: &str) -> Result<f32> {
        let t = self.next(what)?;
        match t.parse::<f32>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => {
                self.pos -= 1;
                Err(self.err(format!("expected a number for {what}, found {t:?}")))
            }
        }
    }

    fn count(&mut self, what: &str) -> Result<usize> {
        let t = self.next(what)?;
        t.parse::<usize>().map_err(|_| {
            self.pos -= 1;
            self.err(format!("expected a whole number for {what}, found {t:?}"))
        })
    }
}

/// Parses BVH text. `path` is only used in error messages.
///
/// # Errors
/// [`ViewerError::Format`] with the line of the first problem.
pub fn parse(text: &str, path: &Path) -> Result<Bvh> {
    let mut tok = Tokens::new(text, path);
    tok.expect("HIERARCHY")
        .map_err(|_| ViewerError::format(path, "not a BVH file (it must start with HIERARCHY)"))?;
    let mut names = Vec::new();
    let mut parents = Vec::new();
    let mut nodes = Vec::new();
    let mut end_sites = Vec::new();
    let mut n_channels = 0usize;
    while tok.peek().is_some_and(|t| t.eq_ignore_ascii_case("ROOT")) {
        tok.next("ROOT")?;
        parse_joint(
            &mut tok,
            None,
            &mut names,
            &mut parents,
            &mut nodes,
            &mut end_sites,
            &mut n_channels,
        )?;
    }
    if names.is_empty() {
        return Err(tok.err("expected ROOT"));
    }
    tok.expect("MOTION")?;
    tok.expect("Frames:")?;
    let n_frames = tok.count("the frame count")?;
    tok.expect("Frame")?;
    tok.expect("Time:")?;
    let frame_time = tok.number("the frame time")?;
    if frame_time <= 0.0 {
        return Err(tok.err(format!("frame time must be positive, got {frame_time}")));
    }
    if n_frames == 0 {
        return Err(tok.err("the file has no frames"));
    }
    let expected = n_frames
        .checked_mul(n_channels)
        .ok_or_else(|| tok.err("frame count too large"))?;
    let remaining = tok.items.len() - tok.pos;
    if remaining != expected {
        return Err(ViewerError::format(
            path,
            format!(
                "MOTION: {n_frames} frames x {n_channels} channels = {expected} values expected, found {remaining}"
            ),
        ));
    }
    let mut values = Vec::with_capacity(expected);
    for _ in 0..expected {
        values.push(tok.number("a channel value")?);
    }

    let n_joints = names.len();
    let mut positions = Vec::with_capacity(n_frames * n_joints);
    let mut world = vec![Affine3A::IDENTITY; n_joints];
    for f in 0..n_frames {
        let frame = &values[f * n_channels..(f + 1) * n_channels];
        for j in 0..n_joints {
            let node: &Node = &nodes[j];
            let mut translation = node.offset;
            let mut rotation = Quat::IDENTITY;
            for (k, ch) in node.channels.iter().enumerate() {
                let v = frame[node.first_channel + k];
                match ch {
                    Channel::Xpos => translation.x += v,
                    Channel::Ypos => translation.y += v,
                    Channel::Zpos => translation.z += v,
                    Channel::Xrot => rotation *= Quat::from_rotation_x(v.to_radians()),
                    Channel::Yrot => rotation *= Quat::from_rotation_y(v.to_radians()),
                    Channel::Zrot => rotation *= Quat::from_rotation_z(v.to_radians()),
                }
            }
            let local = Affine3A::from_rotation_translation(rotation, translation);
            world[j] = match parents[j] {
                Some(p) => world[p] * local,
                None => local,
            };
            positions.push(Vec3::from(world[j].translation));
        }
    }
    Ok(Bvh {
        names,
        parents,
        positions,
        n_frames,
        frame_time,
        end_sites,
    })
}

fn parse_joint(
    tok: &mut Tokens<'_>,
    parent: Option<usize>,
    names: &mut Vec<String>,
    parents: &mut Vec<Option<usize>>,
    nodes: &mut Vec<Node>,
    end_sites: &mut Vec<bool>,
    n_channels: &mut usize,
) -> Result<()> {
    let name = tok.next("a joint name")?.to_string();
    if name == "{" {
        tok.pos -= 1;
        return Err(tok.err("joint has no name"));
    }
    if tok.depth >= MAX_DEPTH {
        return Err(tok.err(format!("joints nested deeper than {MAX_DEPTH} levels")));
    }
    let index = names.len();
    names.push(name);
    parents.push(parent);
    end_sites.push(false);
    tok.expect("{")?;
    tok.expect("OFFSET")?;
    let offset = Vec3::new(
        tok.number("OFFSET x")?,
        tok.number("OFFSET y")?,
        tok.number("OFFSET z")?,
    );
    let mut channels = Vec::new();
    if tok
        .peek()
        .is_some_and(|t| t.eq_ignore_ascii_case("CHANNELS"))
    {
        tok.next("CHANNELS")?;
        let n = tok.count("the channel count")?;
        if n > 6 {
            return Err(tok.err(format!("a joint has at most 6 channels, got {n}")));
        }
        for _ in 0..n {
            let t = tok.next("a channel name")?;
            let ch = match t.to_ascii_lowercase().as_str() {
                "xposition" => Channel::Xpos,
                "yposition" => Channel::Ypos,
                "zposition" => Channel::Zpos,
                "xrotation" => Channel::Xrot,
                "yrotation" => Channel::Yrot,
                "zrotation" => Channel::Zrot,
                _ => {
                    tok.pos -= 1;
                    return Err(tok.err(format!("unknown channel {t:?}")));
                }
            };
            channels.push(ch);
        }
    }
    let first_channel = *n_channels;
    *n_channels += channels.len();
    nodes.push(Node {
        offset,
        channels,
        first_channel,
    });
    loop {
        let t = tok.next("JOINT, End Site or }")?;
        if t == "}" {
            return Ok(());
        }
        if t.eq_ignore_ascii_case("JOINT") {
            tok.depth += 1;
            parse_joint(
                tok,
                Some(index),
                names,
                parents,
                nodes,
                end_sites,
                n_channels,
            )?;
            tok.depth -= 1;
        } else if t.eq_ignore_ascii_case("End") {
            tok.expect("Site")?;
            tok.expect("{")?;
            tok.expect("OFFSET")?;
            let offset = Vec3::new(
                tok.number("OFFSET x")?,
                tok.number("OFFSET y")?,
                tok.number("OFFSET z")?,
            );
            tok.expect("}")?;
            names.push(format!("{}_end", names[index]));
            parents.push(Some(index));
            end_sites.push(true);
            nodes.push(Node {
                offset,
                channels: Vec::new(),
                first_channel: *n_channels,
            });
        } else {
            tok.pos -= 1;
            return Err(tok.err(format!("expected JOINT, End Site or }}, found {t:?}")));
        }
    }
}

/// Reads and parses a BVH file.
///
/// # Errors
/// [`ViewerError::Io`] or [`ViewerError::Format`].
pub fn read(path: &Path) -> Result<Bvh> {
    let bytes = std::fs::read(path).map_err(|e| ViewerError::io(path, e))?;
    let text = std::str::from_utf8(&bytes)
        .map_err(|_| ViewerError::format(path, "not a text file (BVH files are plain text)"))?;
    parse(text, path)
}
