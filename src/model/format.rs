//! The swarmloc interchange format, version 1 (`SPEC.md`, documented in `docs/FORMAT.md`).
//!
//! JSON Lines, one object per line, each with a `type`. Unknown types and unknown fields are
//! ignored; anything else that is wrong is a [`RecordError`] naming file, line and field.
//! Truth records carry no `type` (as in SPEC); the reader also accepts `"type":"truth"`.
//!
//! The reader is pure: it takes bytes and a display name and never touches the filesystem.

use serde::Serialize;
use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::fmt;

/// One two-way exchange as reported by node `from`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RangeRecord {
    pub t: f64,
    pub from: String,
    pub to: String,
    pub range_m: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub range_std_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub azimuth_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub elevation_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angle_std_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub los: Option<bool>,
}

/// A static anchor (known position, world frame).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AnchorRecord {
    pub id: String,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub std_m: Option<f64>,
}

/// An IMU attitude; yaw is usually unknown.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AttitudeRecord {
    pub t: f64,
    pub node: String,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw_rad: Option<f64>,
}

/// A camera fix of a tracked person or object (virtual anchor).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraTrackRecord {
    pub t: f64,
    pub track: String,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// Solver output for one node. Orientation fields are omitted when they are unknown
/// (a node with no usable angle of its own has no observable yaw).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseRecord {
    pub t: f64,
    pub id: String,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub roll_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pitch_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw_rad: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub std_m: Option<f64>,
    pub subgraph: String,
    pub anchored: bool,
}

/// Simulator ground truth for one node.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TruthRecord {
    pub id: String,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    pub anchor: bool,
}

/// Every record type the reader understands.
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    Range(RangeRecord),
    Anchor(AnchorRecord),
    Attitude(AttitudeRecord),
    CameraTrack(CameraTrackRecord),
    Pose(PoseRecord),
    Truth(TruthRecord),
}

/// Why a line was rejected; the `reason()` string is the key of `--skip-bad` counts.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RecordErrorKind {
    #[error("invalid UTF-8")]
    InvalidUtf8,
    #[error("malformed JSON: {0}")]
    MalformedJson(String),
    #[error("not a JSON object")]
    NotAnObject,
    #[error("missing required field")]
    Missing,
    #[error("wrong type: expected {0}")]
    WrongType(&'static str),
    #[error("not a finite number")]
    NonFinite,
    #[error("must be > 0 (got {0})")]
    NotPositive(f64),
    #[error("must be >= 0 (got {0})")]
    Negative(f64),
    #[error("`from` equals `to` ({0:?})")]
    SelfLoop(String),
    #[error("outside {interval} (got {value})")]
    OutOfInterval { interval: &'static str, value: f64 },
    #[error("must be >= {min} (got {value})")]
    TooSmall { min: f64, value: f64 },
    #[error("must be at most {max} in magnitude (got {value})")]
    TooLarge { max: f64, value: f64 },
    #[error("anchor '{id}' defined again with another position (first on line {first_line})")]
    DuplicateAnchor { id: String, first_line: usize },
}

impl RecordErrorKind {
    /// Short stable reason used to count skipped lines.
    pub fn reason(&self) -> &'static str {
        match self {
            Self::InvalidUtf8 => "invalid utf-8",
            Self::MalformedJson(_) => "malformed json",
            Self::NotAnObject => "not an object",
            Self::Missing => "missing field",
            Self::WrongType(_) => "wrong type",
            Self::NonFinite => "non-finite number",
            Self::NotPositive(_) => "non-positive value",
            Self::Negative(_) => "negative value",
            Self::SelfLoop(_) => "from == to",
            Self::OutOfInterval { .. } => "angle out of interval",
            Self::TooSmall { .. } => "value too small",
            Self::TooLarge { .. } => "value too large",
            Self::DuplicateAnchor { .. } => "conflicting anchor",
        }
    }
}

/// A rejected line: `file:line: field 'x': reason`.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordError {
    pub file: String,
    pub line: usize,
    pub field: Option<String>,
    pub kind: RecordErrorKind,
}

impl fmt::Display for RecordError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.field {
            Some(field) => write!(f, "{}:{}: field '{}': {}", self.file, self.line, field, self.kind),
            None => write!(f, "{}:{}: {}", self.file, self.line, self.kind),
        }
    }
}

impl std::error::Error for RecordError {}

/// The result of reading one file: good records (with their line numbers), rejected lines,
/// and how many lines were ignored as unknown types.
#[derive(Clone, Debug, Default)]
pub struct ParsedFile {
    pub records: Vec<(usize, Record)>,
    pub errors: Vec<RecordError>,
    pub ignored_unknown_type: usize,
    /// Angles a device rounded just past their interval (within [`ANGLE_ROUNDING_RAD`]),
    /// clamped back into it.
    pub clamped_angles: usize,
    /// The file ended in a line without its newline that did not parse: the writer was killed
    /// mid-line. It is left out, not counted as an error.
    pub torn_last_line: Option<usize>,
}

use super::rules;
pub use super::rules::ANGLE_ROUNDING_RAD;

thread_local! {
    /// Angles clamped while the current line was parsed.
    static CLAMPED: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

impl ParsedFile {
    /// Rejected lines counted by reason, for `--skip-bad` reports.
    pub fn error_counts(&self) -> BTreeMap<&'static str, usize> {
        let mut m = BTreeMap::new();
        for e in &self.errors {
            *m.entry(e.kind.reason()).or_insert(0) += 1;
        }
        m
    }
}

/// Reads a whole file's bytes. Never panics on any input.
pub fn parse_bytes(file: &str, bytes: &[u8]) -> ParsedFile {
    let mut out = ParsedFile::default();
    // each anchor's first definition: a later one that moves it is an error, not a silent
    // replacement (the same definition again is kept)
    let mut anchors: BTreeMap<String, (usize, AnchorRecord)> = BTreeMap::new();
    let lines = bytes.split(|&b| b == b'\n').count();
    for (i, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line_no = i + 1;
        let err = |field: Option<&str>, kind| RecordError {
            file: file.to_string(),
            line: line_no,
            field: field.map(str::to_string),
            kind,
        };
        let Ok(text) = std::str::from_utf8(raw) else {
            out.errors.push(err(None, RecordErrorKind::InvalidUtf8));
            continue;
        };
        let text = text.trim();
        if text.is_empty() {
            continue;
        }
        let value: Value = match serde_json::from_str(text) {
            Ok(v) => v,
            Err(e) => {
                out.errors.push(err(None, RecordErrorKind::MalformedJson(e.to_string())));
                continue;
            }
        };
        let Value::Object(obj) = value else {
            out.errors.push(err(None, RecordErrorKind::NotAnObject));
            continue;
        };
        CLAMPED.with(|c| c.set(0));
        let parsed = parse_object(&obj);
        match parsed {
            Ok(Some(r)) => {
                if let Record::Anchor(a) = &r {
                    match anchors.get(&a.id) {
                        Some((first, b)) if b != a => {
                            let kind = RecordErrorKind::DuplicateAnchor { id: a.id.clone(), first_line: *first };
                            out.errors.push(err(Some("id"), kind));
                            continue;
                        }
                        Some(_) => {}
                        None => {
                            anchors.insert(a.id.clone(), (line_no, a.clone()));
                        }
                    }
                }
                out.clamped_angles += CLAMPED.with(|c| c.get());
                out.records.push((line_no, r))
            }
            Ok(None) => out.ignored_unknown_type += 1,
            Err((field, kind)) => out.errors.push(err(field, kind)),
        }
    }
    // the last piece has no newline (it is empty when the file ends with one): a writer killed
    // mid-line, when it does not parse
    let unterminated = !bytes.is_empty() && !bytes.ends_with(b"\n");
    let cut = |e: &RecordError| matches!(e.kind, RecordErrorKind::MalformedJson(_) | RecordErrorKind::InvalidUtf8);
    if unterminated && out.errors.last().is_some_and(|e| e.line == lines && cut(e)) {
        out.errors.pop();
        out.torn_last_line = Some(lines);
    }
    out
}

type FieldResult<T> = Result<T, (Option<&'static str>, RecordErrorKind)>;

struct Fields<'a>(&'a Map<String, Value>);

impl Fields<'_> {
    fn opt_num(&self, k: &'static str) -> FieldResult<Option<f64>> {
        match self.0.get(k) {
            None | Some(Value::Null) => Ok(None),
            // serde_json rejects NaN/Infinity literals, so a finite check covers huge exponents
            Some(Value::Number(n)) => match n.as_f64() {
                Some(x) if x.is_finite() => Ok(Some(x)),
                _ => Err((Some(k), RecordErrorKind::NonFinite)),
            },
            Some(_) => Err((Some(k), RecordErrorKind::WrongType("number"))),
        }
    }
    fn num(&self, k: &'static str) -> FieldResult<f64> {
        self.opt_num(k)?.ok_or((Some(k), RecordErrorKind::Missing))
    }
    /// A field that must obey `rule` when present.
    fn checked(&self, k: &'static str, rule: fn(f64) -> Result<f64, RecordErrorKind>) -> FieldResult<Option<f64>> {
        self.opt_num(k)?.map(rule).transpose().map_err(|e| (Some(k), e))
    }
    fn std(&self, k: &'static str) -> FieldResult<Option<f64>> {
        self.checked(k, rules::std)
    }
    /// A coordinate (see [`rules::coordinate`]), required.
    fn coord(&self, k: &'static str) -> FieldResult<f64> {
        self.checked(k, rules::coordinate)?.ok_or((Some(k), RecordErrorKind::Missing))
    }
    fn string(&self, k: &'static str) -> FieldResult<String> {
        match self.0.get(k) {
            None | Some(Value::Null) => Err((Some(k), RecordErrorKind::Missing)),
            Some(Value::String(s)) if !s.is_empty() => Ok(s.clone()),
            Some(Value::String(_)) => Err((Some(k), RecordErrorKind::WrongType("non-empty string"))),
            Some(_) => Err((Some(k), RecordErrorKind::WrongType("string"))),
        }
    }
    fn opt_bool(&self, k: &'static str) -> FieldResult<Option<bool>> {
        match self.0.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::Bool(b)) => Ok(Some(*b)),
            Some(_) => Err((Some(k), RecordErrorKind::WrongType("bool or null"))),
        }
    }
    fn bool(&self, k: &'static str) -> FieldResult<bool> {
        self.opt_bool(k)?.ok_or((Some(k), RecordErrorKind::Missing))
    }
}

fn clamped(v: f64) -> f64 {
    CLAMPED.with(|c| c.set(c.get() + 1));
    v
}

fn azimuth(k: &'static str, v: Option<f64>) -> FieldResult<Option<f64>> {
    v.map(rules::azimuth).transpose().map_err(|e| (Some(k), e))
}

fn elevation(k: &'static str, v: Option<f64>) -> FieldResult<Option<f64>> {
    match v.map(rules::elevation).transpose().map_err(|e| (Some(k), e))? {
        Some((a, true)) => Ok(Some(clamped(a))),
        other => Ok(other.map(|(a, _)| a)),
    }
}

fn parse_object(obj: &Map<String, Value>) -> FieldResult<Option<Record>> {
    let f = Fields(obj);
    let kind = match obj.get("type") {
        None => "truth",
        Some(Value::String(s)) => s.as_str(),
        Some(_) => return Err((Some("type"), RecordErrorKind::WrongType("string"))),
    };
    let rec = match kind {
        "range" => {
            let from = f.string("from")?;
            let to = f.string("to")?;
            let t = f.num("t")?;
            let range_m = rules::range_m(f.num("range_m")?).map_err(|e| (Some("range_m"), e))?;
            if from == to {
                return Err((Some("to"), RecordErrorKind::SelfLoop(from)));
            }
            Record::Range(RangeRecord {
                t,
                range_m,
                range_std_m: f.std("range_std_m")?,
                azimuth_rad: azimuth("azimuth_rad", f.opt_num("azimuth_rad")?)?,
                elevation_rad: elevation("elevation_rad", f.opt_num("elevation_rad")?)?,
                angle_std_rad: f.std("angle_std_rad")?,
                los: f.opt_bool("los")?,
                from,
                to,
            })
        }
        "anchor" => {
            let std_m = f.checked("std_m", rules::anchor_std)?;
            Record::Anchor(AnchorRecord {
                id: f.string("id")?,
                x: f.coord("x")?,
                y: f.coord("y")?,
                z: f.coord("z")?,
                std_m,
            })
        }
        "attitude" => Record::Attitude(AttitudeRecord {
            t: f.num("t")?,
            node: f.string("node")?,
            roll_rad: azimuth("roll_rad", Some(f.num("roll_rad")?))?.unwrap_or_default(),
            pitch_rad: elevation("pitch_rad", Some(f.num("pitch_rad")?))?.unwrap_or_default(),
            yaw_rad: azimuth("yaw_rad", f.opt_num("yaw_rad")?)?,
        }),
        "camera_track" => Record::CameraTrack(CameraTrackRecord {
            t: f.num("t")?,
            track: f.string("track")?,
            x: f.coord("x")?,
            y: f.coord("y")?,
            z: f.coord("z")?,
        }),
        "pose" => Record::Pose(PoseRecord {
            t: f.num("t")?,
            id: f.string("id")?,
            x: f.coord("x")?,
            y: f.coord("y")?,
            z: f.coord("z")?,
            roll_rad: f.opt_num("roll_rad")?,
            pitch_rad: f.opt_num("pitch_rad")?,
            yaw_rad: f.opt_num("yaw_rad")?,
            std_m: f.opt_num("std_m")?,
            subgraph: match obj.get("subgraph") {
                Some(Value::String(s)) => s.clone(),
                Some(Value::Number(n)) => n.to_string(),
                None | Some(Value::Null) => String::from("0"),
                Some(_) => return Err((Some("subgraph"), RecordErrorKind::WrongType("string"))),
            },
            anchored: f.opt_bool("anchored")?.unwrap_or(false),
        }),
        "truth" => Record::Truth(TruthRecord {
            id: f.string("id")?,
            x: f.coord("x")?,
            y: f.coord("y")?,
            z: f.coord("z")?,
            roll_rad: f.opt_num("roll_rad")?.unwrap_or(0.0),
            pitch_rad: f.opt_num("pitch_rad")?.unwrap_or(0.0),
            yaw_rad: f.opt_num("yaw_rad")?.unwrap_or(0.0),
            anchor: f.bool("anchor").unwrap_or(false),
        }),
        _ => return Ok(None),
    };
    Ok(Some(rec))
}

/// Serialises one record as a JSON line (without the newline). Truth records have no `type`.
pub fn to_line(rec: &Record) -> String {
    fn tagged<T: Serialize>(kind: &str, v: &T) -> String {
        let mut value = serde_json::to_value(v).unwrap_or(Value::Null);
        if let Value::Object(m) = &mut value {
            let mut out = Map::new();
            out.insert("type".into(), Value::String(kind.into()));
            out.extend(std::mem::take(m));
            return Value::Object(out).to_string();
        }
        value.to_string()
    }
    match rec {
        Record::Range(r) => tagged("range", r),
        Record::Anchor(r) => tagged("anchor", r),
        Record::Attitude(r) => tagged("attitude", r),
        Record::CameraTrack(r) => tagged("camera_track", r),
        Record::Pose(r) => tagged("pose", r),
        Record::Truth(r) => serde_json::to_string(r).unwrap_or_default(),
    }
}

/// Serialises records as a JSON Lines document.
pub fn to_jsonl<'a>(recs: impl IntoIterator<Item = &'a Record>) -> String {
    let mut s = String::new();
    for r in recs {
        s.push_str(&to_line(r));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn one(line: &str) -> Result<Record, RecordError> {
        let p = parse_bytes("m.jsonl", format!("{line}\n").as_bytes());
        if let Some(e) = p.errors.into_iter().next() {
            return Err(e);
        }
        Ok(p.records.into_iter().next().map(|(_, r)| r).expect("one record"))
    }

    #[test]
    fn range_round_trip() {
        let r = Record::Range(RangeRecord {
            t: 1.5,
            from: "a".into(),
            to: "b".into(),
            range_m: 3.25,
            range_std_m: Some(0.1),
            azimuth_rad: Some(0.5),
            elevation_rad: Some(-0.1),
            angle_std_rad: None,
            los: Some(true),
        });
        let line = to_line(&r);
        assert!(line.starts_with(r#"{"type":"range""#), "{line}");
        assert_eq!(one(&line).unwrap(), r);
    }

    /// An elevation a device rounded to ±1.5708 is read as ±π/2 and counted; one further out is
    /// still an error.
    #[test]
    fn elevations_rounded_past_the_pole_are_clamped_and_counted() {
        let base = r#""type":"range","t":0,"from":"a","to":"b","range_m":2,"azimuth_rad":0.1"#;
        let p = parse_bytes(
            "f",
            format!("{{{base},\"elevation_rad\":1.5708}}\n{{{base},\"elevation_rad\":-1.5708}}\n").as_bytes(),
        );
        assert!(p.errors.is_empty(), "{:?}", p.errors);
        assert_eq!(p.clamped_angles, 2);
        let Record::Range(r) = &p.records[1].1 else { panic!("a range") };
        assert_eq!(r.elevation_rad, Some(-FRAC_PI_2));
        let p = parse_bytes("f", format!("{{{base},\"elevation_rad\":1.5709}}\n").as_bytes());
        assert_eq!((p.errors.len(), p.clamped_angles), (1, 0));
        assert_eq!(p.errors[0].field.as_deref(), Some("elevation_rad"));
    }

    #[test]
    fn unknown_types_and_fields_are_ignored() {
        let p = parse_bytes("f", b"{\"type\":\"wifi\",\"x\":1}\n\n{\"type\":\"anchor\",\"id\":\"a\",\"x\":1,\"y\":2,\"z\":3,\"color\":\"red\"}\n");
        assert!(p.errors.is_empty());
        assert_eq!(p.ignored_unknown_type, 1);
        assert_eq!(p.records.len(), 1);
        assert_eq!(p.records[0].0, 3, "line numbers count blank lines");
    }

    fn err_of(line: &str) -> (Option<String>, &'static str, String) {
        let e = one(line).unwrap_err();
        (e.field.clone(), e.kind.reason(), e.to_string())
    }

    #[test]
    fn each_bad_input_names_line_and_field() {
        let base = r#""type":"range","t":0,"from":"a","to":"b""#;
        let cases: Vec<(String, Option<&str>, &str)> = vec![
            (format!("{{{base}}}"), Some("range_m"), "missing field"),
            (format!("{{{base},\"range_m\":-1}}"), Some("range_m"), "non-positive value"),
            (format!("{{{base},\"range_m\":0}}"), Some("range_m"), "non-positive value"),
            (format!("{{{base},\"range_m\":\"3\"}}"), Some("range_m"), "wrong type"),
            (format!("{{{base},\"range_m\":1e999}}"), None, "malformed json"),
            (format!("{{{base},\"range_m\":2,\"azimuth_rad\":4}}"), Some("azimuth_rad"), "angle out of interval"),
            (
                format!("{{{base},\"range_m\":2,\"azimuth_rad\":-3.1415926535897931}}"),
                Some("azimuth_rad"),
                "angle out of interval",
            ),
            (format!("{{{base},\"range_m\":2,\"elevation_rad\":1.6}}"), Some("elevation_rad"), "angle out of interval"),
            (format!("{{{base},\"range_m\":2,\"range_std_m\":0}}"), Some("range_std_m"), "non-positive value"),
            (r#"{"type":"range","t":0,"from":"a","to":"a","range_m":1}"#.into(), Some("to"), "from == to"),
            (format!("{{{base},\"range_m\":2,\"range_std_m\":1e-200}}"), Some("range_std_m"), "value too small"),
            (format!("{{{base},\"range_m\":2,\"angle_std_rad\":1e-9}}"), Some("angle_std_rad"), "value too small"),
            (r#"{"type":"anchor","id":"a","x":1e12,"y":0,"z":0}"#.into(), Some("x"), "value too large"),
            (r#"{"type":"anchor","id":"a","x":1,"y":0,"z":0,"std_m":1e-300}"#.into(), Some("std_m"), "value too small"),
            (r#"{"type":"range","t":0,"from":7,"to":"a","range_m":1}"#.into(), Some("from"), "wrong type"),
            (r#"{"type":"range","t":0,"from":"a","to":"b","range_m":1"#.into(), None, "malformed json"),
            ("# comment".into(), None, "malformed json"),
            ("[1,2]".into(), None, "not an object"),
            (r#"{"type":"anchor","id":"a","x":1,"y":2}"#.into(), Some("z"), "missing field"),
            (r#"{"type":"attitude","t":0,"node":"a","roll_rad":0.1}"#.into(), Some("pitch_rad"), "missing field"),
        ];
        for (line, field, reason) in cases {
            let (f, r, msg) = err_of(&line);
            assert_eq!(f.as_deref(), field, "{line} -> {msg}");
            assert_eq!(r, reason, "{line} -> {msg}");
            assert!(msg.starts_with("m.jsonl:1:"), "{msg}");
        }
    }

    #[test]
    fn an_anchor_moved_by_a_later_line_is_an_error_and_the_first_is_kept() {
        let text = concat!(
            r#"{"type":"anchor","id":"a","x":1,"y":2,"z":3}"#,
            "\n",
            r#"{"type":"anchor","id":"a","x":1,"y":2,"z":3}"#,
            "\n",
            r#"{"type":"anchor","id":"a","x":9,"y":2,"z":3}"#,
            "\n"
        );
        let p = parse_bytes("a.jsonl", text.as_bytes());
        assert_eq!(p.records.len(), 2, "the same definition again is kept");
        assert!(p.records.iter().all(|(_, r)| matches!(r, Record::Anchor(a) if a.x == 1.0)));
        assert_eq!(p.errors.len(), 1);
        assert_eq!(p.errors[0].line, 3);
        assert!(p.errors[0].to_string().contains("first on line 1"), "{}", p.errors[0]);
    }

    #[test]
    fn a_torn_last_line_is_left_out_and_said() {
        let text = "{\"type\":\"anchor\",\"id\":\"a\",\"x\":1,\"y\":2,\"z\":3}\n{\"type\":\"ran";
        let p = parse_bytes("m.jsonl", text.as_bytes());
        assert_eq!((p.records.len(), p.errors.len(), p.torn_last_line), (1, 0, Some(2)));
        // a bad line that ends with its newline is an error as ever
        let p = parse_bytes("m.jsonl", format!("{text}\n").as_bytes());
        assert_eq!((p.errors.len(), p.torn_last_line), (1, None));
    }

    #[test]
    fn garbage_bytes_never_panic() {
        let p = parse_bytes("g", &[0xff, 0xfe, b'\n', b'{', 0x80, b'\n', b'{', b'}']);
        assert_eq!(p.errors.len(), 3);
        assert_eq!(p.errors[0].kind, RecordErrorKind::InvalidUtf8);
        assert_eq!(p.errors[2].field.as_deref(), Some("id"), "typeless object is a truth record");
    }

    #[test]
    fn truth_has_no_type() {
        let t = Record::Truth(TruthRecord {
            id: "n3".into(),
            x: 1.0,
            y: 2.0,
            z: 3.0,
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 1.0,
            anchor: false,
        });
        let line = to_line(&t);
        assert!(!line.contains("type"));
        assert_eq!(one(&line).unwrap(), t);
    }
}
