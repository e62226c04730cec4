//! The strict TOML loader: every error names the file, the line and the
//! dotted key, so an operator can go straight to the broken line.
//!
//! Parsing happens in two passes over the same text. The first builds toml's
//! span-preserving tree ([`toml::de::DeTable`]) and records, for every key
//! and array element, where it is written ([`SourceMap`]). The second
//! deserializes the typed value from that tree. Errors of either pass carry a
//! byte span, which the map turns into a line and a key path; validation
//! errors ([`Invalid`]) carry a key path, which the map turns into the line
//! where that key (or, if it is not written, its nearest written parent) is.
//!
//! Key paths are dotted with `[i]` for array elements, including arrays of
//! tables: `joints[2].limits_deg`, `profiles.peg.stiffness_matrix[1][3]`.
//! A key that is not a bare TOML key is quoted: `profiles."a.b"`.

use std::collections::HashMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

use super::{Invalid, Validate};

/// A configuration file that cannot be used, located as precisely as the
/// loader can: the file always, the 1-based line and the dotted key when known.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub struct ConfigError {
    /// The file, as the caller named it.
    pub file: PathBuf,
    /// 1-based line of the offending key or value, when known.
    pub line: Option<usize>,
    /// Dotted key path (`joints[2].limits_deg`), when known.
    pub key: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl ConfigError {
    /// An error about the file as a whole (unreadable, wrong encoding).
    pub fn about_file(file: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self {
            file: file.into(),
            line: None,
            key: None,
            message: message.into(),
        }
    }
}

impl fmt::Display for ConfigError {
    /// `file:line: key: message`, leaving out the parts that are unknown.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": {key}")?;
        }
        write!(f, ": {}", self.message)
    }
}

/// Parses and validates `text` as a `T`; `origin` names the file in errors.
pub fn parse_toml<T: DeserializeOwned + Validate>(
    text: &str,
    origin: &Path,
) -> Result<T, ConfigError> {
    let (value, map) = parse_toml_spanned::<T>(text, origin)?;
    value.validate().map_err(|e| map.invalid(e))?;
    Ok(value)
}

/// Reads, parses and validates the file at `path` as a `T`.
pub fn load_toml<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = read_config_file(path)?;
    parse_toml(&text, path)
}

/// Parses `text` as a `T` without validating it and returns the source map
/// too, for types that are built in a further fallible step or cross-checked
/// against other files, so those errors can still name their line.
pub fn parse_toml_spanned<T: DeserializeOwned>(
    text: &str,
    origin: &Path,
) -> Result<(T, SourceMap), ConfigError> {
    let (root, errors) = DeTable::parse_recoverable(text);
    let map = SourceMap::new(origin, text, &root);
    if let Some(e) = errors.first() {
        return Err(map.spanned(e.span(), e.message(), None, true));
    }
    match T::deserialize(toml::de::Deserializer::from(root)) {
        Ok(v) => Ok((v, map)),
        Err(e) => Err(map.spanned(e.span(), e.message(), missing_field(e.message()), false)),
    }
}

/// Reads `path` as UTF-8 text; the error names the file.
pub fn read_config_file(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path)
        .map_err(|e| ConfigError::about_file(path, format!("cannot read: {e}")))
}

/// The field name in serde's "missing field `x`" message.
fn missing_field(message: &str) -> Option<&str> {
    message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split_once('`'))
        .map(|(name, _)| name)
}

/// One written key or array element.
#[derive(Clone, Debug)]
struct Node {
    /// Canonical key path.
    path: String,
    /// Span of the key, for table entries.
    key_span: Option<Range<usize>>,
    /// Span of the value (for a `[table]`, its header).
    value_span: Range<usize>,
}

impl Node {
    /// Byte offset of the line this node is written on.
    fn offset(&self) -> usize {
        self.key_span.as_ref().unwrap_or(&self.value_span).start
    }

    /// Width of the narrowest of this node's spans that contains `span`.
    fn containing_width(&self, span: &Range<usize>) -> Option<usize> {
        [self.key_span.as_ref(), Some(&self.value_span)]
            .into_iter()
            .flatten()
            .filter(|s| s.start < s.end && s.start <= span.start && span.end <= s.end)
            .map(|s| s.end - s.start)
            .min()
    }
}

/// Where every key of one parsed file is written: maps dotted key paths to
/// lines and byte spans to key paths.
#[derive(Clone, Debug)]
pub struct SourceMap {
    file: PathBuf,
    line_starts: Vec<usize>,
    nodes: Vec<Node>,
    by_path: HashMap<String, usize>,
}

impl SourceMap {
    fn new(origin: &Path, text: &str, root: &Spanned<DeTable<'_>>) -> Self {
        let line_starts = std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        let mut nodes = Vec::new();
        walk_table(&mut nodes, "", root.get_ref());
        let by_path = nodes
            .iter()
            .enumerate()
            .map(|(i, n)| (n.path.clone(), i))
            .collect();
        Self {
            file: origin.to_path_buf(),
            line_starts,
            nodes,
            by_path,
        }
    }

    /// The file this map describes.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// The 1-based line where `key` is written, or where its nearest written
    /// parent is (a key left out is reported at its table). `None` when not
    /// even the first segment is written, or the key path does not parse.
    pub fn line_of(&self, key: &str) -> Option<usize> {
        let segments = parse_key_path(key)?;
        (1..=segments.len()).rev().find_map(|n| {
            let idx = self.by_path.get(&render_key_path(&segments[..n]))?;
            Some(self.line_at(self.nodes[*idx].offset()))
        })
    }

    /// True when `key` itself is written in the file (not just a parent).
    pub fn is_written(&self, key: &str) -> bool {
        parse_key_path(key).is_some_and(|s| self.by_path.contains_key(&render_key_path(&s)))
    }

    /// A located error for `key`.
    pub fn error(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError {
            file: self.file.clone(),
            line: self.line_of(key),
            key: Some(key.to_owned()),
            message: message.into(),
        }
    }

    /// A located error for a validation failure.
    pub fn invalid(&self, e: Invalid) -> ConfigError {
        self.error(&e.key, e.message)
    }

    /// 1-based line of byte `offset`.
    fn line_at(&self, offset: usize) -> usize {
        self.line_starts.partition_point(|&s| s <= offset)
    }

    /// Locates a parse or deserialize error from its span. `missing` is a
    /// field the error says is absent: its key is the table's path plus it.
    fn spanned(
        &self,
        span: Option<Range<usize>>,
        message: &str,
        missing: Option<&str>,
        syntax: bool,
    ) -> ConfigError {
        let message = message.trim_end().to_owned();
        let Some(span) = span else {
            return ConfigError {
                file: self.file.clone(),
                line: None,
                key: missing.map(str::to_owned),
                message,
            };
        };
        // The document root has the empty span 0..0: an error there (a
        // missing top-level key) is about the file, not about line 1.
        // A syntax error is always somewhere in the text, line 1 included.
        let at_root = !syntax && span.start == 0 && span.end == 0;
        let node = if at_root { None } else { self.node_at(&span) };
        let parent = node.map(|n| n.path.as_str()).unwrap_or("");
        let key = match missing {
            Some(field) => Some(join_key(parent, field)),
            None if parent.is_empty() => None,
            None => Some(parent.to_owned()),
        };
        let line = match node {
            Some(n) if missing.is_some() => Some(self.line_at(n.offset())),
            _ if at_root => None,
            _ => Some(self.line_at(span.start)),
        };
        // A syntax error inside a value spanning lines (an array left open)
        // is found where the parser gave up; say where its key is written.
        let mut message = message;
        if let (true, Some(n), Some(l)) = (syntax, node, line) {
            let keyed = self.keyed_ancestor(n);
            let written = self.line_at(keyed.offset());
            if written != l {
                message.push_str(&format!(
                    " (in `{}`, written at line {written})",
                    keyed.path
                ));
            }
        }
        ConfigError {
            file: self.file.clone(),
            line,
            key,
            message,
        }
    }

    /// `n` itself if it is a table entry, else the entry whose value holds
    /// the array `n` is an element of.
    fn keyed_ancestor<'a>(&'a self, mut n: &'a Node) -> &'a Node {
        while n.key_span.is_none() {
            let Some(parent) = n
                .path
                .rfind('[')
                .and_then(|i| self.by_path.get(&n.path[..i]))
            else {
                break;
            };
            n = &self.nodes[*parent];
        }
        n
    }

    /// The deepest, narrowest written node containing `span`; failing that
    /// (a syntax error between keys), the last key written on its line
    /// before it.
    fn node_at(&self, span: &Range<usize>) -> Option<&Node> {
        let depth = |n: &Node| n.path.len();
        let containing = self
            .nodes
            .iter()
            .filter_map(|n| n.containing_width(span).map(|w| (n, w)))
            .min_by(|(a, wa), (b, wb)| wa.cmp(wb).then(depth(b).cmp(&depth(a))))
            .map(|(n, _)| n);
        containing.or_else(|| {
            let line = self.line_at(span.start);
            self.nodes
                .iter()
                .filter(|n| {
                    n.key_span.is_some()
                        && n.offset() <= span.start
                        && self.line_at(n.offset()) == line
                })
                .max_by_key(|n| (n.offset(), depth(n)))
        })
    }
}

fn walk_table(nodes: &mut Vec<Node>, path: &str, table: &DeTable<'_>) {
    for (k, v) in table.iter() {
        let child = join_key(path, k.get_ref());
        nodes.push(Node {
            path: child.clone(),
            key_span: Some(k.span()),
            value_span: v.span(),
        });
        walk_value(nodes, &child, v);
    }
}

fn walk_value(nodes: &mut Vec<Node>, path: &str, value: &Spanned<DeValue<'_>>) {
    match value.get_ref() {
        DeValue::Table(t) => walk_table(nodes, path, t),
        DeValue::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                let child = format!("{path}[{i}]");
                nodes.push(Node {
                    path: child.clone(),
                    key_span: None,
                    value_span: e.span(),
                });
                walk_value(nodes, &child, e);
            }
        }
        _ => {}
    }
}

/// Appends the table key `name` to the dotted path `parent`, quoting it when
/// it is not a bare TOML key. Use this to build [`Invalid`] keys from names
/// written in a file (profile names, preset names).
pub fn join_key(parent: &str, name: &str) -> String {
    let segment = quote_key(name);
    if parent.is_empty() {
        segment
    } else {
        format!("{parent}.{segment}")
    }
}

fn is_bare_key(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

fn quote_key(name: &str) -> String {
    if is_bare_key(name) {
        return name.to_owned();
    }
    let mut s = String::with_capacity(name.len() + 2);
    s.push('"');
    for c in name.chars() {
        if c == '"' || c == '\\' {
            s.push('\\');
        }
        s.push(c);
    }
    s.push('"');
    s
}

/// One step of a key path.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Segment {
    Key(String),
    Index(usize),
}

fn render_key_path(segments: &[Segment]) -> String {
    let mut s = String::new();
    for seg in segments {
        match seg {
            Segment::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(&quote_key(k));
            }
            Segment::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Parses `a.b[2]."c.d"[0][1]` into segments; `None` if malformed.
fn parse_key_path(path: &str) -> Option<Vec<Segment>> {
    let mut out = Vec::new();
    let mut chars = path.chars().peekable();
    let mut expect_key = true;
    while let Some(&c) = chars.peek() {
        match c {
            '[' => {
                chars.next();
                let mut digits = String::new();
                while let Some(d) = chars.next_if(char::is_ascii_digit) {
                    digits.push(d);
                }
                if chars.next() != Some(']') || out.is_empty() {
                    return None;
                }
                out.push(Segment::Index(digits.parse().ok()?));
                expect_key = false;
            }
            '.' if !expect_key => {
                chars.next();
                expect_key = true;
            }
            '"' if expect_key => {
                chars.next();
                let mut key = String::new();
                loop {
                    match chars.next()? {
                        '"' => break,
                        '\\' => key.push(chars.next()?),
                        other => key.push(other),
                    }
                }
                out.push(Segment::Key(key));
                expect_key = false;
            }
            _ if expect_key => {
                let mut key = String::new();
                while let Some(k) =
                    chars.next_if(|k| k.is_ascii_alphanumeric() || *k == '-' || *k == '_')
                {
                    key.push(k);
                }
                if key.is_empty() {
                    return None;
                }
                out.push(Segment::Key(key));
                expect_key = false;
            }
            _ => return None,
        }
    }
    if expect_key && !out.is_empty() {
        return None;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Joint {
        name: String,
        limits_deg: [f64; 2],
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Gains {
        stiffness: [f64; 3],
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Doc {
        model: String,
        rate_hz: f64,
        joints: Vec<Joint>,
        gains: std::collections::BTreeMap<String, Gains>,
    }

    impl Validate for Doc {
        fn validate(&self) -> Result<(), Invalid> {
            if self.rate_hz <= 0.0 {
                return Err(Invalid::new("rate_hz", "must be positive"));
            }
            for (i, j) in self.joints.iter().enumerate() {
                if j.limits_deg[0] >= j.limits_deg[1] {
                    return Err(Invalid::new(
                        format!("joints[{i}].limits_deg"),
                        "lower ≥ upper",
                    ));
                }
                if j.limits_deg[1] > 720.0 {
                    return Err(Invalid::new(
                        format!("joints[{i}].limits_deg[1]"),
                        "too large",
                    ));
                }
            }
            for (name, g) in &self.gains {
                if let Some(k) = g.stiffness.iter().position(|v| *v <= 0.0) {
                    return Err(Invalid::new(
                        format!("{}.stiffness[{k}]", join_key("gains", name)),
                        "not positive",
                    ));
                }
            }
            if self.model.is_empty() {
                return Err(Invalid::new("model.name", "missing"));
            }
            Ok(())
        }
    }

    /// Lines are numbered in the comments so the expectations can be checked by eye.
    const GOOD: &str = r#"model = "irb120"      # 1
rate_hz = 250.0       # 2
                      # 3
[[joints]]            # 4
name = "j1"           # 5
limits_deg = [-165, 165]
                      # 7
[[joints]]            # 8
name = "j2"           # 9
limits_deg = [        # 10
  -110,               # 11
  110,                # 12
]                     # 13
                      # 14
[[joints]]            # 15
name = "j3"           # 16
limits_deg = [-110, 70]
                      # 18
[gains.peg]           # 19
stiffness = [1.0, 2.0, 3.0]
                      # 21
[gains."odd.name"]    # 22
stiffness = [1.0, 2.0, 3.0]
"#;

    fn origin() -> &'static Path {
        Path::new("config/test.toml")
    }

    fn err(text: &str) -> ConfigError {
        parse_toml::<Doc>(text, origin()).unwrap_err()
    }

    fn replace_line(n: usize, with: &str) -> String {
        GOOD.lines()
            .enumerate()
            .map(|(i, l)| if i + 1 == n { with } else { l })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn the_good_document_parses() {
        let d = parse_toml::<Doc>(GOOD, origin()).unwrap();
        assert_eq!(d.joints[1].limits_deg, [-110.0, 110.0]);
        assert_eq!(d.joints[2].name, "j3");
        assert_eq!(d.gains.len(), 2);
    }

    #[test]
    fn a_syntax_error_names_its_line_and_key() {
        let e = err(&replace_line(17, "limits_deg = [-110, 70,, 80]"));
        assert_eq!(e.file, origin());
        assert_eq!(e.line, Some(17), "{e}");
        assert!(
            e.key
                .as_deref()
                .unwrap()
                .starts_with("joints[2].limits_deg"),
            "{e}"
        );

        // An array left open: TOML reads on to the next header, so the
        // parser fails there; the message says where the key was written.
        let e = err(&replace_line(17, "limits_deg = [-110, 70"));
        assert_eq!(e.line, Some(19), "{e}");
        assert!(
            e.message
                .ends_with("(in `joints[2].limits_deg`, written at line 17)"),
            "{e}"
        );

        let e = err(&replace_line(2, "rate_hz = 250.0.0"));
        assert_eq!(e.line, Some(2), "{e}");
        assert_eq!(e.key.as_deref(), Some("rate_hz"), "{e}");

        let e = err(&replace_line(20, "stiffness == [1.0]"));
        assert_eq!(e.line, Some(20), "{e}");
    }

    #[test]
    fn an_unknown_key_names_its_line_and_key() {
        let e = err(&replace_line(9, "nmae = \"j2\""));
        assert_eq!(e.line, Some(9), "{e}");
        assert_eq!(e.key.as_deref(), Some("joints[1].nmae"), "{e}");
        assert!(e.message.contains("unknown field `nmae`"), "{e}");

        let e = err(&replace_line(3, "rate = 3"));
        assert_eq!((e.line, e.key.as_deref()), (Some(3), Some("rate")), "{e}");
    }

    #[test]
    fn a_wrong_type_names_its_line_and_key() {
        let e = err(&replace_line(2, "rate_hz = \"fast\""));
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("rate_hz")),
            "{e}"
        );
        assert!(e.message.contains("invalid type"), "{e}");

        // An element of a multi-line array inside an array of tables.
        let e = err(&replace_line(12, "  \"110\","));
        assert_eq!(e.line, Some(12), "{e}");
        assert_eq!(e.key.as_deref(), Some("joints[1].limits_deg[1]"), "{e}");

        let e = err(&replace_line(23, "stiffness = [1.0, 2.0]"));
        assert_eq!(e.line, Some(23), "{e}");
        assert_eq!(
            e.key.as_deref(),
            Some("gains.\"odd.name\".stiffness"),
            "{e}"
        );
    }

    #[test]
    fn a_missing_key_names_its_table() {
        let e = err(&replace_line(16, "# no name"));
        assert_eq!(e.key.as_deref(), Some("joints[2].name"), "{e}");
        assert_eq!(e.line, Some(15), "{e}");

        let e = err(&replace_line(1, "# no model"));
        assert_eq!(e.key.as_deref(), Some("model"), "{e}");
        assert_eq!(e.line, None, "{e}");
        assert_eq!(
            e.to_string(),
            "config/test.toml: model: missing field `model`"
        );
    }

    #[test]
    fn a_validation_error_deep_in_an_array_of_tables_names_its_line() {
        let e = err(&replace_line(17, "limits_deg = [70, -110]"));
        assert_eq!(e.line, Some(17), "{e}");
        assert_eq!(e.key.as_deref(), Some("joints[2].limits_deg"));
        assert_eq!(
            e.to_string(),
            "config/test.toml:17: joints[2].limits_deg: lower ≥ upper"
        );

        // An element on its own line of a multi-line array.
        let e = err(&replace_line(12, "  1000,"));
        assert_eq!(e.line, Some(12), "{e}");
        assert_eq!(e.key.as_deref(), Some("joints[1].limits_deg[1]"));

        let e = err(&replace_line(2, "rate_hz = -1"));
        assert_eq!(e.line, Some(2), "{e}");

        let e = err(&replace_line(23, "stiffness = [1.0, 0.0, 3.0]"));
        assert_eq!(e.line, Some(23), "{e}");
        assert_eq!(e.key.as_deref(), Some("gains.\"odd.name\".stiffness[1]"));
    }

    #[test]
    fn a_key_not_written_falls_back_to_its_nearest_parent() {
        let e = err(&replace_line(1, "model = \"\""));
        assert_eq!(e.key.as_deref(), Some("model.name"));
        assert_eq!(e.line, Some(1), "{e}");
        let (_, map) = parse_toml_spanned::<Doc>(GOOD, origin()).unwrap();
        assert_eq!(map.line_of("gains.peg.damping"), Some(19));
        assert_eq!(map.line_of("joints[7].name"), Some(4));
        assert_eq!(map.line_of("nowhere.at_all"), None);
        assert_eq!(map.line_of("bad..path"), None);
    }

    #[test]
    fn an_unreadable_file_is_named() {
        let e = load_toml::<Doc>(Path::new("/nonexistent/ptwl/x.toml")).unwrap_err();
        assert_eq!(e.file, Path::new("/nonexistent/ptwl/x.toml"));
        assert!(
            e.to_string()
                .starts_with("/nonexistent/ptwl/x.toml: cannot read"),
            "{e}"
        );
    }

    #[test]
    fn key_paths_round_trip() {
        for p in ["a", "a.b[2].c", "m[0][5]", "p.\"x.y\".k", "p.\"q\\\"r\""] {
            let segs = parse_key_path(p).unwrap();
            assert_eq!(render_key_path(&segs), p);
        }
        for bad in ["a..b", "[0]", "a.", "a[x]", "a b"] {
            assert!(parse_key_path(bad).is_none(), "{bad}");
        }
        assert_eq!(join_key("", "peg"), "peg");
        assert_eq!(join_key("profiles", "bottle-cap"), "profiles.bottle-cap");
        assert_eq!(join_key("profiles", "a b"), "profiles.\"a b\"");
    }
}
