//! A YAML tree that remembers where every node came from.
//!
//! Experiment files are validated before anything runs, and every error must
//! name the file, line and column of the offending key. Serde-based YAML
//! crates lose positions once a value is deserialized, so we build our own
//! small tree from `saphyr-parser`'s event stream and convert it to typed
//! config by hand (see `config::load`). Scalars are resolved with the YAML 1.2
//! core schema: `null`/`~`, `true`/`false`, integers, floats; quoted scalars
//! are always strings, as are `!!str` ones. Anchors and aliases copy nodes,
//! and the merge key `<<` of YAML 1.1 gives the values PyYAML gives (what
//! most experiment configs in the field are written for): `<<: *base` or
//! `<<: [*a, *b]` gives the mapping every key of those mappings it does not
//! write itself, an earlier one's over a later one's. The merged keys stand
//! where `<<` is written, in the list's order (PyYAML puts them first, the
//! list's last mapping's first), since the order of `methods` is the order
//! of the jobs and the report's rows; one `<<` a mapping, as every key.

use std::fmt;

use saphyr_parser::{Event, Parser, ScalarStyle, Span};

/// Where a node starts: 1-based line and column, as editors show them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Pos {
    pub line: usize,
    pub col: usize,
}

impl Pos {
    fn from_span(span: &Span) -> Pos {
        Pos {
            line: span.start.line(),
            col: span.start.col() + 1,
        }
    }
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.col)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Seq(Vec<Node>),
    /// Keys in file order; duplicate keys are rejected while parsing.
    Map(Vec<(Key, Node)>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Key {
    pub name: String,
    pub pos: Pos,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub value: Value,
    pub pos: Pos,
}

impl Node {
    pub fn new(value: Value, pos: Pos) -> Node {
        Node { value, pos }
    }

    /// A short name for the node's type, for "expected X, found Y" messages.
    pub fn type_name(&self) -> &'static str {
        match self.value {
            Value::Null => "null",
            Value::Bool(_) => "a boolean",
            Value::Int(_) => "an integer",
            Value::Float(_) => "a float",
            Value::Str(_) => "a string",
            Value::Seq(_) => "a list",
            Value::Map(_) => "a mapping",
        }
    }

    pub fn get(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Map(entries) => entries.iter().find(|(k, _)| k.name == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// Entry `i` of a list.
    pub fn at(&self, i: usize) -> Option<&Node> {
        match &self.value {
            Value::Seq(items) => items.get(i),
            _ => None,
        }
    }
}

/// A syntax error, or a structural one such as a duplicate key.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntaxError {
    pub pos: Pos,
    pub message: String,
}

/// The largest document read, in bytes: experiment files are a few KiB.
pub const MAX_BYTES: usize = 4 << 20;

/// Parses one YAML document. An empty document is `Null`.
pub fn parse(text: &str) -> Result<Node, SyntaxError> {
    if text.len() > MAX_BYTES {
        return Err(SyntaxError {
            pos: Pos { line: 1, col: 1 },
            message: format!(
                "the file is {} bytes; experiment files are read up to {MAX_BYTES}",
                text.len()
            ),
        });
    }
    let mut builder = Builder::default();
    for item in Parser::new_from_str(text) {
        let (event, span) = item.map_err(|e| SyntaxError {
            pos: Pos {
                line: e.marker().line(),
                col: e.marker().col() + 1,
            },
            message: e.info().to_string(),
        })?;
        if builder.event(event, &span)? {
            break;
        }
    }
    Ok(builder
        .root
        .unwrap_or(Node::new(Value::Null, Pos { line: 1, col: 1 })))
}

/// Parses a scalar given on the command line (`--set key=VALUE`) with the
/// same rules as a plain scalar in a file, so `1e-3` is a float and `[0, 1]`
/// a list.
pub fn parse_value(text: &str, pos: Pos) -> Result<Node, SyntaxError> {
    let mut node = parse(text)?;
    relocate(&mut node, pos);
    Ok(node)
}

fn relocate(node: &mut Node, pos: Pos) {
    node.pos = pos;
    match &mut node.value {
        Value::Seq(items) => items.iter_mut().for_each(|n| relocate(n, pos)),
        Value::Map(entries) => entries.iter_mut().for_each(|(k, v)| {
            k.pos = pos;
            relocate(v, pos);
        }),
        _ => {}
    }
}

enum Open {
    Seq(Vec<Node>, Pos, usize),
    Map(OpenMap),
}

struct OpenMap {
    entries: Vec<(Key, Node)>,
    /// The key whose value comes next.
    pending: Option<Pending>,
    pos: Pos,
    anchor: usize,
    /// A merge key's value with the number of entries written before it,
    /// where its keys go (file order decides the order of methods and jobs).
    merge: Option<(usize, Node)>,
}

enum Pending {
    Key(Key),
    /// A plain, untagged `<<` (a quoted or `!!str` one is an ordinary key).
    Merge,
}

/// The most values a document may hold once aliases are expanded: far
/// above any experiment file, far below what exhausts memory (a "billion
/// laughs" file of nine nested aliases would expand to 10⁹).
pub const MAX_VALUES: usize = 200_000;

#[derive(Default)]
struct Builder {
    stack: Vec<Open>,
    /// Anchored nodes with the number of values each holds.
    anchors: Vec<(usize, Node, usize)>,
    root: Option<Node>,
    documents: usize,
    /// Values built so far, aliases counted as copies.
    values: usize,
}

fn count_values(node: &Node) -> usize {
    1 + match &node.value {
        Value::Seq(items) => items.iter().map(count_values).sum(),
        Value::Map(entries) => entries.iter().map(|(_, v)| 1 + count_values(v)).sum(),
        _ => 0,
    }
}

impl Builder {
    /// Feeds one event; returns true once the first document is complete.
    fn event(&mut self, event: Event<'_>, span: &Span) -> Result<bool, SyntaxError> {
        let pos = Pos::from_span(span);
        match event {
            Event::DocumentStart(_) => {
                self.documents += 1;
                if self.documents > 1 {
                    return Err(SyntaxError {
                        pos,
                        message: "an experiment file holds one YAML document; found a second `---`"
                            .into(),
                    });
                }
            }
            Event::Scalar(text, style, anchor, tag) => {
                self.grow(1, pos)?;
                // `!!str 12` is a string, as a quoted one is; other tags
                // are not read (the typed config says what it expects).
                let as_string = tag.as_ref().is_some_and(|t| t.suffix == "str");
                if style == ScalarStyle::Plain
                    && !as_string
                    && text == "<<"
                    && let Some(Open::Map(map)) = self.stack.last_mut()
                    && map.pending.is_none()
                {
                    if map.merge.is_some() {
                        return Err(SyntaxError {
                            pos,
                            message: "a second merge key `<<` in one mapping; give one a list: `<<: [*a, *b]`".into(),
                        });
                    }
                    map.pending = Some(Pending::Merge);
                    return Ok(false);
                }
                let value = if style == ScalarStyle::Plain && !as_string {
                    resolve_plain(&text)
                } else {
                    Value::Str(text.into_owned())
                };
                self.push(Node::new(value, pos), anchor)?;
            }
            Event::Alias(id) => {
                let found = self
                    .anchors
                    .iter()
                    .rposition(|(a, ..)| *a == id)
                    .ok_or_else(|| SyntaxError {
                        pos,
                        message: "alias to an unknown anchor".into(),
                    })?;
                // Counted before the copy is made, so a bomb never allocates.
                self.grow(self.anchors[found].2, pos)?;
                let node = self.anchors[found].1.clone();
                self.push(node, 0)?;
            }
            Event::SequenceStart(anchor, _) => {
                self.grow(1, pos)?;
                self.stack.push(Open::Seq(Vec::new(), pos, anchor))
            }
            Event::MappingStart(anchor, _) => {
                self.grow(1, pos)?;
                self.stack.push(Open::Map(OpenMap {
                    entries: Vec::new(),
                    pending: None,
                    pos,
                    anchor,
                    merge: None,
                }))
            }
            Event::SequenceEnd | Event::MappingEnd => {
                let (node, anchor) = match self.stack.pop() {
                    Some(Open::Seq(items, pos, anchor)) => {
                        (Node::new(Value::Seq(items), pos), anchor)
                    }
                    Some(Open::Map(map)) => {
                        let (pos, anchor) = (map.pos, map.anchor);
                        (Node::new(Value::Map(merged(map)?), pos), anchor)
                    }
                    None => unreachable!("the parser balances collection events"),
                };
                self.push(node, anchor)?;
            }
            Event::DocumentEnd => return Ok(self.root.is_some()),
            Event::StreamStart | Event::StreamEnd | Event::Nothing => {}
        }
        Ok(false)
    }

    fn grow(&mut self, by: usize, pos: Pos) -> Result<(), SyntaxError> {
        self.values = self.values.saturating_add(by);
        if self.values > MAX_VALUES {
            return Err(SyntaxError {
                pos,
                message: format!(
                    "the document holds more than {MAX_VALUES} values once its aliases are expanded; is this an alias bomb?"
                ),
            });
        }
        Ok(())
    }

    fn push(&mut self, node: Node, anchor: usize) -> Result<(), SyntaxError> {
        if anchor != 0 {
            let size = count_values(&node);
            self.anchors.push((anchor, node.clone(), size));
        }
        match self.stack.last_mut() {
            None => self.root = Some(node),
            Some(Open::Seq(items, ..)) => items.push(node),
            Some(Open::Map(OpenMap {
                entries,
                pending,
                merge,
                ..
            })) => match pending.take() {
                None => {
                    let name = match node.value {
                        Value::Str(s) => s,
                        Value::Int(i) => i.to_string(),
                        Value::Bool(b) => b.to_string(),
                        Value::Float(f) => f.to_string(),
                        Value::Null => "null".to_string(),
                        Value::Seq(_) | Value::Map(_) => {
                            return Err(SyntaxError {
                                pos: node.pos,
                                message: "mapping keys must be plain words, not lists or mappings"
                                    .into(),
                            });
                        }
                    };
                    if let Some((first, _)) = entries.iter().find(|(k, _)| k.name == name) {
                        return Err(SyntaxError {
                            pos: node.pos,
                            message: format!(
                                "duplicate key `{name}` (first given at line {})",
                                first.pos.line
                            ),
                        });
                    }
                    *pending = Some(Pending::Key(Key {
                        name,
                        pos: node.pos,
                    }));
                }
                Some(Pending::Key(key)) => entries.push((key, node)),
                Some(Pending::Merge) => *merge = Some((entries.len(), node)),
            },
        }
        Ok(())
    }
}

/// A finished mapping's entries with its merge key's mappings in the merge
/// key's place: each of their keys the mapping does not write itself, the
/// first mapping's over a later one's (PyYAML's reading of YAML 1.1's merge
/// key; it is not in YAML 1.2, whose parsers leave `<<` an ordinary key).
fn merged(map: OpenMap) -> Result<Vec<(Key, Node)>, SyntaxError> {
    let OpenMap {
        mut entries, merge, ..
    } = map;
    let Some((at, value)) = merge else {
        return Ok(entries);
    };
    let sources = match value.value {
        Value::Seq(items) => items,
        one => vec![Node::new(one, value.pos)],
    };
    let mut taken: Vec<(Key, Node)> = Vec::new();
    for source in sources {
        let Value::Map(source_entries) = source.value else {
            return Err(SyntaxError {
                pos: source.pos,
                message: format!(
                    "a merge key `<<` takes a mapping or a list of mappings (e.g. `<<: *base`), found {}",
                    source.type_name()
                ),
            });
        };
        for (key, node) in source_entries {
            let written = |e: &(Key, Node)| e.0.name == key.name;
            if !entries.iter().any(written) && !taken.iter().any(written) {
                taken.push((key, node));
            }
        }
    }
    entries.splice(at..at, taken);
    Ok(entries)
}

fn resolve_plain(text: &str) -> Value {
    match text {
        "" | "~" | "null" | "Null" | "NULL" => return Value::Null,
        "true" | "True" | "TRUE" => return Value::Bool(true),
        "false" | "False" | "FALSE" => return Value::Bool(false),
        ".inf" | ".Inf" | ".INF" | "+.inf" => return Value::Float(f64::INFINITY),
        "-.inf" | "-.Inf" | "-.INF" => return Value::Float(f64::NEG_INFINITY),
        ".nan" | ".NaN" | ".NAN" => return Value::Float(f64::NAN),
        _ => {}
    }
    let digits = text.strip_prefix(['-', '+']).unwrap_or(text);
    if !digits.is_empty()
        && digits.bytes().all(|b| b.is_ascii_digit())
        && let Ok(i) = text.parse::<i64>()
    {
        return Value::Int(i);
    }
    if let Some(hex) = text.strip_prefix("0x")
        && let Ok(i) = i64::from_str_radix(hex, 16)
    {
        return Value::Int(i);
    }
    let looks_numeric = digits
        .bytes()
        .next()
        .is_some_and(|b| b.is_ascii_digit() || b == b'.')
        && digits
            .bytes()
            .all(|b| b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'-' | b'+'));
    if looks_numeric && let Ok(f) = text.parse::<f64>() {
        return Value::Float(f);
    }
    Value::Str(text.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scalar(text: &str) -> Value {
        parse(text).unwrap().value
    }

    #[test]
    fn core_schema_scalars() {
        assert_eq!(scalar("12"), Value::Int(12));
        assert_eq!(scalar("-3"), Value::Int(-3));
        assert_eq!(scalar("1e-3"), Value::Float(1e-3));
        assert_eq!(scalar("0.5"), Value::Float(0.5));
        assert_eq!(scalar("true"), Value::Bool(true));
        assert_eq!(scalar("~"), Value::Null);
        assert_eq!(scalar("'12'"), Value::Str("12".into()));
        assert_eq!(scalar("1.0.2"), Value::Str("1.0.2".into()));
        assert_eq!(scalar("30m"), Value::Str("30m".into()));
        assert_eq!(scalar("yes"), Value::Str("yes".into()));
    }

    #[test]
    fn positions_are_one_based() {
        let root = parse("a: 1\nb:\n  c: [x, y]\n").unwrap();
        let b = root.get("b").unwrap();
        let c = b.get("c").unwrap();
        assert_eq!(c.pos, Pos { line: 3, col: 6 });
        let Value::Map(entries) = &b.value else {
            panic!()
        };
        assert_eq!(entries[0].0.pos, Pos { line: 3, col: 3 });
    }

    #[test]
    fn duplicate_keys_are_errors() {
        let err = parse("a: 1\nb: 2\na: 3\n").unwrap_err();
        assert_eq!(err.pos, Pos { line: 3, col: 1 });
        assert!(err.message.contains("duplicate key `a`"), "{}", err.message);
    }

    #[test]
    fn anchors_and_aliases_copy_nodes() {
        let root = parse("base: &b {x: 1}\nother: *b\n").unwrap();
        assert_eq!(
            root.get("other").unwrap().get("x").unwrap().value,
            Value::Int(1)
        );
    }

    fn keys(node: &Node) -> Vec<&str> {
        let Value::Map(entries) = &node.value else {
            panic!("not a mapping: {node:?}")
        };
        entries.iter().map(|(k, _)| k.name.as_str()).collect()
    }

    #[test]
    fn a_merge_key_gives_the_keys_not_written_beside_it() {
        // The mapping's own `x` wins though it comes after the merge key
        // (the value PyYAML gives); `y` comes in where `<<` stands.
        let root = parse("base: &b {x: 1, y: 2}\nm:\n  a: 1\n  <<: *b\n  b: 3\n  x: 9\n").unwrap();
        let m = root.get("m").unwrap();
        assert_eq!(keys(m), ["a", "y", "b", "x"]);
        assert_eq!(m.get("x").unwrap().value, Value::Int(9));
        assert_eq!(m.get("y").unwrap().value, Value::Int(2));
        // A merged value is placed where it was written: the anchor's line.
        assert_eq!(m.get("y").unwrap().pos, Pos { line: 1, col: 20 });
    }

    #[test]
    fn in_a_list_of_merges_the_first_mapping_wins() {
        let root = parse("a: &a {k: 1}\nb: &b {k: 2, j: 2}\nm: {<<: [*a, *b]}\n").unwrap();
        let m = root.get("m").unwrap();
        assert_eq!(keys(m), ["k", "j"]);
        assert_eq!(m.get("k").unwrap().value, Value::Int(1));
    }

    #[test]
    fn a_quoted_or_tagged_merge_key_is_an_ordinary_key() {
        for text in [
            "a: &a {k: 1}\nm: {'<<': *a}\n",
            "a: &a {k: 1}\nm: {!!str <<: *a}\n",
        ] {
            let root = parse(text).unwrap();
            assert_eq!(keys(root.get("m").unwrap()), ["<<"], "{text}");
        }
        assert_eq!(scalar("!!str 12"), Value::Str("12".into()));
    }

    #[test]
    fn a_merge_of_what_is_not_a_mapping_is_an_error_at_it() {
        let err = parse("m:\n  <<: [{k: 1}, 3]\n").unwrap_err();
        assert_eq!(err.pos, Pos { line: 2, col: 16 });
        assert!(err.message.contains("found an integer"), "{}", err.message);
        let err = parse("m:\n  <<: {k: 1}\n  <<: {j: 1}\n").unwrap_err();
        assert_eq!(err.pos, Pos { line: 3, col: 3 });
        assert!(
            err.message.contains("a second merge key"),
            "{}",
            err.message
        );
    }

    #[test]
    fn merges_count_against_the_alias_bound() {
        // Each level holds two merged copies of the one before: 2^20 values.
        let mut text = String::from("a0: &a0 {k: 1}\n");
        for i in 1..=20 {
            let prev = i - 1;
            text += &format!("a{i}: &a{i} {{x: {{<<: *a{prev}}}, y: {{<<: *a{prev}}}}}\n");
        }
        let err = parse(&text).unwrap_err();
        assert!(err.message.contains("alias bomb"), "{}", err.message);
    }

    #[test]
    fn syntax_errors_have_positions() {
        let err = parse("a: [1, 2\nb: 3\n").unwrap_err();
        assert!(err.pos.line >= 1);
    }
}
