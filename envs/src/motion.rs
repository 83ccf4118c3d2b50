//! Reference motions: frames × sites × xyz marker positions, loaded from MJPC keyframe XML
//! (`<mujoco><keyframe><key mpos=".."/>`, 30 fps, as in `../shared/motions/cmu`) or from a
//! plain CSV (`frame,site,x,y,z`), and resampled to a control rate by linear interpolation.
use std::path::{Path, PathBuf};

/// The 16 marker sites of the CMU clips, in their `mpos` order.
pub const CMU_SITES: [&str; 16] = [
    "pelvis",
    "head",
    "ltoe",
    "rtoe",
    "lheel",
    "rheel",
    "lknee",
    "rknee",
    "lhand",
    "rhand",
    "lelbow",
    "relbow",
    "lshoulder",
    "rshoulder",
    "lhip",
    "rhip",
];

/// Frame rate of MJPC keyframe clips.
pub const KEYFRAME_FPS: f64 = 30.0;

/// A motion file could not be used.
#[derive(Debug, thiserror::Error)]
#[error("motion file {path}: {message}")]
pub struct MotionError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong and what was expected.
    pub message: String,
}

/// A reference motion.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// Clip name (the key prefix, or the file stem).
    pub name: String,
    /// Frames per second.
    pub fps: f64,
    /// Marker names, one per site column.
    pub sites: Vec<String>,
    /// `frames[t][j]` = position of site `j` at frame `t` (metres, world frame, z up).
    pub frames: Vec<Vec<[f64; 3]>>,
    /// First-frame joint configuration, when the file has one (keyframe `qpos`).
    pub qpos0: Option<Vec<f64>>,
    /// First-frame joint velocity, when the file has one (keyframe `qvel`).
    pub qvel0: Option<Vec<f64>>,
}

impl Motion {
    /// Loads a `.xml` (MJPC keyframes) or `.csv` file.
    pub fn load(path: &Path) -> Result<Self, MotionError> {
        let err = |m: String| MotionError {
            path: path.to_path_buf(),
            message: m,
        };
        let text =
            std::fs::read_to_string(path).map_err(|e| err(format!("cannot be read: {e}")))?;
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("xml") => Self::from_keyframe_xml(&text, path),
            Some("csv") => Self::from_csv(&text, path),
            _ => Err(err(
                "unknown format: expected a .xml (MJPC keyframes) or .csv (frame,site,x,y,z) file"
                    .into(),
            )),
        }
    }

    /// Parses MJPC keyframe XML: one `<key mpos="3·16 numbers">` per frame, at 30 fps.
    pub fn from_keyframe_xml(text: &str, path: &Path) -> Result<Self, MotionError> {
        let err = |m: String| MotionError {
            path: path.to_path_buf(),
            message: m,
        };
        let doc =
            roxmltree::Document::parse(text).map_err(|e| err(format!("not valid XML: {e}")))?;
        let root = doc.root_element();
        if root.tag_name().name() != "mujoco" {
            return Err(err(format!(
                "root element is <{}>, expected <mujoco>",
                root.tag_name().name()
            )));
        }
        let keyframe = root
            .children()
            .find(|n| n.has_tag_name("keyframe"))
            .ok_or_else(|| err("no <keyframe> element under <mujoco>".into()))?;
        let n_values = CMU_SITES.len() * 3;
        let (mut frames, mut qpos0, mut qvel0, mut name) = (Vec::new(), None, None, String::new());
        for (i, key) in keyframe
            .children()
            .filter(|n| n.has_tag_name("key"))
            .enumerate()
        {
            let line = doc.text_pos_at(key.range().start).row;
            let label = key
                .attribute("name")
                .map(str::to_string)
                .unwrap_or_else(|| format!("#{}", i + 1));
            let mpos = key.attribute("mpos").ok_or_else(|| {
                err(format!("line {line}: <key name=\"{label}\"> has no `mpos` attribute (expected {n_values} numbers: 16 sites × xyz)"))
            })?;
            let vals = numbers(mpos).map_err(|tok| {
                err(format!(
                    "line {line}: key \"{label}\": `mpos` has a non-number `{tok}`"
                ))
            })?;
            if vals.len() != n_values {
                return Err(err(format!(
                    "line {line}: key \"{label}\": `mpos` has {} numbers, expected {n_values} (16 sites × xyz)",
                    vals.len()
                )));
            }
            frames.push(vals.chunks(3).map(|c| [c[0], c[1], c[2]]).collect());
            if i == 0 {
                name = label
                    .rsplit_once('_')
                    .map(|(p, _)| p.to_string())
                    .unwrap_or(label.clone());
                for (attr, slot) in [("qpos", &mut qpos0), ("qvel", &mut qvel0)] {
                    if let Some(v) = key.attribute(attr) {
                        *slot = Some(numbers(v).map_err(|tok| {
                            err(format!(
                                "line {line}: key \"{label}\": `{attr}` has a non-number `{tok}`"
                            ))
                        })?);
                    }
                }
            }
        }
        if frames.is_empty() {
            return Err(err("<keyframe> holds no <key> elements".into()));
        }
        let sites = CMU_SITES.iter().map(|s| s.to_string()).collect();
        Ok(Self {
            name,
            fps: KEYFRAME_FPS,
            sites,
            frames,
            qpos0,
            qvel0,
        })
    }

    /// Parses `frame,site,x,y,z` rows (a header line is required; an optional `# fps=N`
    /// comment line sets the rate, default 30). Every frame must list the same sites.
    pub fn from_csv(text: &str, path: &Path) -> Result<Self, MotionError> {
        let err = |m: String| MotionError {
            path: path.to_path_buf(),
            message: m,
        };
        let mut fps = KEYFRAME_FPS;
        let mut rows: Vec<(usize, String, [f64; 3], usize)> = Vec::new();
        let mut header_seen = false;
        for (i, line) in text.lines().enumerate() {
            let ln = i + 1;
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            if let Some(c) = line.strip_prefix('#') {
                if let Some(v) = c.trim().strip_prefix("fps=") {
                    fps = v
                        .trim()
                        .parse()
                        .ok()
                        .filter(|f: &f64| *f > 0.0)
                        .ok_or_else(|| {
                            err(format!("line {ln}: `# fps=` needs a positive number"))
                        })?;
                }
                continue;
            }
            if !header_seen {
                let cols: Vec<&str> = line.split(',').map(str::trim).collect();
                if cols != ["frame", "site", "x", "y", "z"] {
                    return Err(err(format!(
                        "line {ln}: header is `{line}`, expected `frame,site,x,y,z`"
                    )));
                }
                header_seen = true;
                continue;
            }
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            if cols.len() != 5 {
                return Err(err(format!(
                    "line {ln}: {} fields, expected 5 (frame,site,x,y,z)",
                    cols.len()
                )));
            }
            let frame: usize = cols[0].parse().map_err(|_| {
                err(format!(
                    "line {ln}: frame `{}` is not a non-negative integer",
                    cols[0]
                ))
            })?;
            let mut p = [0.0; 3];
            for k in 0..3 {
                p[k] = cols[2 + k]
                    .parse()
                    .ok()
                    .filter(|v: &f64| v.is_finite())
                    .ok_or_else(|| {
                        err(format!(
                            "line {ln}: `{}` is not a finite number",
                            cols[2 + k]
                        ))
                    })?;
            }
            rows.push((frame, cols[1].to_string(), p, ln));
        }
        if rows.is_empty() {
            return Err(err(
                "no data rows (expected `frame,site,x,y,z` lines after the header)".into(),
            ));
        }
        let first = rows[0].0;
        let sites: Vec<String> = rows
            .iter()
            .take_while(|r| r.0 == first)
            .map(|r| r.1.clone())
            .collect();
        let mut frames: Vec<Vec<[f64; 3]>> = Vec::new();
        for chunk in rows.chunks(sites.len()) {
            let f = chunk[0].0;
            if f != first + frames.len() {
                return Err(err(format!(
                    "line {}: frame {f} out of order, expected frame {}",
                    chunk[0].3,
                    first + frames.len()
                )));
            }
            if chunk.len() != sites.len()
                || chunk.iter().zip(&sites).any(|(r, s)| r.0 != f || &r.1 != s)
            {
                return Err(err(format!(
                    "line {}: frame {f} must list the sites {:?} in that order",
                    chunk[0].3, sites
                )));
            }
            frames.push(chunk.iter().map(|r| r.2).collect());
        }
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            name,
            fps,
            sites,
            frames,
            qpos0: None,
            qvel0: None,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }
    /// Whether there are no frames (never true for a loaded motion).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
    /// Duration in seconds from the first to the last frame.
    pub fn duration(&self) -> f64 {
        (self.len().saturating_sub(1)) as f64 / self.fps
    }

    /// Site positions at time `t` (seconds), linearly interpolated, clamped to the clip.
    pub fn at(&self, t: f64) -> Vec<[f64; 3]> {
        let x = (t * self.fps).clamp(0.0, (self.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.len() - 1);
        let j = (i + 1).min(self.len() - 1);
        let w = x - i as f64;
        self.frames[i]
            .iter()
            .zip(&self.frames[j])
            .map(|(a, b)| [0, 1, 2].map(|k| a[k] + w * (b[k] - a[k])))
            .collect()
    }

    /// The motion resampled at `rate` Hz over its whole duration (last frame included).
    pub fn resample(&self, rate: f64) -> Motion {
        let n = (self.duration() * rate).floor() as usize + 1;
        let frames = (0..n).map(|k| self.at(k as f64 / rate)).collect();
        Motion {
            fps: rate,
            frames,
            ..self.clone()
        }
    }

    /// The first `seconds` of the motion.
    pub fn truncate(&self, seconds: f64) -> Motion {
        let n = ((seconds * self.fps).floor() as usize + 1).clamp(1, self.len());
        Motion {
            frames: self.frames[..n].to_vec(),
            ..self.clone()
        }
    }
}

fn numbers(s: &str) -> Result<Vec<f64>, String> {
    s.split_whitespace()
        .map(|t| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| t.to_string())
        })
        .collect()
}

/// The clips in a folder (`*.xml` and `*.csv`), sorted by file name.
pub fn clips_in(dir: &Path) -> Result<Vec<PathBuf>, MotionError> {
    let rd = std::fs::read_dir(dir).map_err(|e| MotionError {
        path: dir.to_path_buf(),
        message: format!("cannot list the folder: {e}"),
    })?;
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            matches!(
                p.extension().and_then(|e| e.to_str()),
                Some("xml") | Some("csv")
            )
        })
        .collect();
    v.sort();
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(name: &str, n: usize) -> String {
        let vals: Vec<String> = (0..n).map(|i| format!("{}", i as f64 * 0.1)).collect();
        format!("<key name=\"{name}\" mpos=\"{}\"/>", vals.join(" "))
    }

    #[test]
    fn parses_keyframes_and_interpolates() {
        let xml = format!(
            "<mujoco><keyframe>{}{}</keyframe></mujoco>",
            key("walk_1", 48),
            key("walk_2", 48).replace("mpos=\"0 ", "mpos=\"3 ")
        );
        let m = Motion::from_keyframe_xml(&xml, Path::new("x.xml")).unwrap();
        assert_eq!((m.len(), m.name.as_str(), m.sites.len()), (2, "walk", 16));
        assert_eq!(m.at(0.5 / 30.0)[0][0], 1.5, "halfway between 0 and 3");
        assert_eq!(m.at(10.0)[0][0], 3.0, "clamped at the end");
        let r = m.resample(60.0);
        assert_eq!(r.len(), 3);
        assert_eq!(r.frames[1][0][0], 1.5);
    }

    #[test]
    fn rejects_malformed_files_with_the_reason() {
        let p = Path::new("clip.xml");
        let err = |xml: &str| Motion::from_keyframe_xml(xml, p).unwrap_err().to_string();
        let keys = |k: String| format!("<mujoco><keyframe>{k}</keyframe></mujoco>");
        for (xml, reason) in [
            (keys(key("a_1", 47)), "47 numbers, expected 48"),
            (
                keys("<key name=\"a_1\" qpos=\"1\"/>".into()),
                "no `mpos` attribute",
            ),
            ("<mujoco><worldbody/></mujoco>".into(), "no <keyframe>"),
            ("<mujoco><keyframe>".into(), "not valid XML"),
            (keys(key("a_1", 48).replace("0.1 ", "x ")), "non-number `x`"),
        ] {
            let e = err(&xml);
            assert!(e.contains("clip.xml") && e.contains(reason), "{e}");
        }
    }

    #[test]
    fn csv_round_trip_and_errors() {
        let p = Path::new("m.csv");
        let ok = "# fps=10\nframe,site,x,y,z\n0,a,0,0,0\n0,b,1,1,1\n1,a,1,0,0\n1,b,2,1,1\n";
        let m = Motion::from_csv(ok, p).unwrap();
        assert_eq!(
            (m.fps, m.len(), m.sites.clone()),
            (10.0, 2, vec!["a".to_string(), "b".to_string()])
        );
        assert_eq!(m.at(0.05)[1], [1.5, 1.0, 1.0]);
        for (csv, reason) in [
            ("frame,site,x,y\n", "expected `frame,site,x,y,z`"),
            (
                "frame,site,x,y,z\n0,a,0,0,0\n0,b,1,1,1\n1,a,1,0,0\n",
                "must list the sites",
            ),
            ("frame,site,x,y,z\n0,a,0,nan,0\n", "not a finite number"),
        ] {
            let e = Motion::from_csv(csv, p).unwrap_err().to_string();
            assert!(e.contains(reason), "{e}");
        }
    }
}
