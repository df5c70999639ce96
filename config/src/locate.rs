//! Finding keys in the TOML source: which line defines a key path such as
//! `gpio.outputs.ok.offset` or `parts[1].bank`, and which key a line defines. serde
//! drops positions once a file is parsed, so validation errors (which work on typed
//! values) get their line from here.
//!
//! The scanner understands what a config file needs: `[table]` and `[[array]]`
//! headers (array entries become `name[i]`), `key = value` lines with bare, quoted or
//! dotted keys, inline tables (`ok = { offset = 23 }` defines `ok` and `ok.offset` on
//! that line), comments, and values that span lines (arrays, `"""` strings), whose inner
//! lines define nothing. It runs only on files that already parsed.

/// Every key path defined in `text`, with its 1-based line, in file order.
pub fn key_lines(text: &str) -> Vec<(String, usize)> {
    let mut out = Vec::new();
    let mut table = String::new();
    let mut arrays: Vec<(String, usize)> = Vec::new();
    let mut skip: Option<Skip> = None;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        if let Some(s) = skip {
            skip = s.after_line(raw);
            continue;
        }
        let line = strip_comment(raw).trim();
        if line.is_empty() {
            continue;
        }
        if let Some(name) = line.strip_prefix("[[").and_then(|l| l.strip_suffix("]]")) {
            let name = join_key(name);
            let idx = match arrays.iter_mut().find(|(n, _)| *n == name) {
                Some((_, c)) => {
                    *c += 1;
                    *c
                }
                None => {
                    arrays.push((name.clone(), 0));
                    0
                }
            };
            table = format!("{name}[{idx}]");
            out.push((table.clone(), line_no));
        } else if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = prefix_arrays(&join_key(name), &arrays);
            out.push((table.clone(), line_no));
        } else if let Some((key, value)) = split_pair(line) {
            let path = child(&table, &join_key(key));
            out.push((path.clone(), line_no));
            let value = value.trim();
            if value.starts_with('{') {
                inline_table(&path, value, line_no, &mut out);
            }
            skip = Skip::start(value);
        }
    }
    out
}

/// The 1-based line that defines `path`, else the line of its nearest defined parent
/// (a missing key is reported at its table), else `None`.
pub fn line_of(text: &str, path: &str) -> Option<usize> {
    let keys = key_lines(text);
    if let Some((_, l)) = keys.iter().find(|(k, _)| k == path) {
        return Some(*l);
    }
    keys.iter()
        .filter(|(k, _)| {
            path.strip_prefix(k.as_str())
                .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
        })
        .max_by_key(|(k, _)| k.len())
        .map(|(_, l)| *l)
}

/// The key path defined on 1-based `line`; where several are (an inline table), the
/// one whose last segment is `hint`, else the last one.
pub fn key_at(text: &str, line: usize, hint: Option<&str>) -> Option<String> {
    let on_line: Vec<String> = key_lines(text)
        .into_iter()
        .filter(|(_, l)| *l == line)
        .map(|(k, _)| k)
        .collect();
    hint.and_then(|h| {
        on_line
            .iter()
            .rev()
            .find(|k| k.rsplit('.').next() == Some(h))
            .cloned()
    })
    .or_else(|| on_line.last().cloned())
}

/// 1-based line and column of byte `offset` in `text`.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text.as_bytes()[..offset.min(text.len())];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |p| p + 1);
    let col = String::from_utf8_lossy(&before[start..]).chars().count() + 1;
    (line, col)
}

#[derive(Clone, Copy, Debug)]
enum Skip {
    /// Inside a multi-line array or inline value: bracket depth still open.
    Brackets(i32),
    /// Inside a `"""` or `'''` string.
    String(&'static str),
}

impl Skip {
    fn start(value: &str) -> Option<Skip> {
        for q in ["\"\"\"", "'''"] {
            if let Some(rest) = value.strip_prefix(q) {
                return (!rest.contains(q)).then_some(Skip::String(q));
            }
        }
        let depth = bracket_depth(value);
        (depth > 0).then_some(Skip::Brackets(depth))
    }

    fn after_line(self, raw: &str) -> Option<Skip> {
        match self {
            Skip::String(q) => (!raw.contains(q)).then_some(self),
            Skip::Brackets(d) => {
                let d = d + bracket_depth(strip_comment(raw));
                (d > 0).then_some(Skip::Brackets(d))
            }
        }
    }
}

/// Net `[`/`{` minus `]`/`}` outside strings.
fn bracket_depth(s: &str) -> i32 {
    let mut depth = 0;
    let mut quote: Option<char> = None;
    let mut prev = ' ';
    for c in s.chars() {
        match quote {
            Some(q) if c == q && prev != '\\' => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                _ => {}
            },
        }
        prev = c;
    }
    depth
}

/// The line without a trailing `# comment` (a `#` inside a string is kept).
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev = ' ';
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q && prev != '\\' => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' => return &line[..i],
            None => {}
        }
        prev = c;
    }
    line
}

/// `key = value` split at the first `=` outside quotes.
fn split_pair(s: &str) -> Option<(&str, &str)> {
    let mut quote: Option<char> = None;
    for (i, c) in s.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '=' => return Some((&s[..i], &s[i + 1..])),
            None => {}
        }
    }
    None
}

/// A possibly dotted, possibly quoted key as a dotted path of bare segments.
fn join_key(key: &str) -> String {
    key.split('.')
        .map(|p| p.trim().trim_matches('"').trim_matches('\''))
        .collect::<Vec<_>>()
        .join(".")
}

fn child(table: &str, key: &str) -> String {
    if table.is_empty() {
        key.to_owned()
    } else {
        format!("{table}.{key}")
    }
}

/// `[parts.roi]` after `[[parts]]` belongs to the last `parts` entry.
fn prefix_arrays(name: &str, arrays: &[(String, usize)]) -> String {
    for (a, idx) in arrays {
        if let Some(rest) = name.strip_prefix(a.as_str()) {
            if rest.starts_with('.') {
                return format!("{a}[{idx}]{rest}");
            }
        }
    }
    name.to_owned()
}

/// Records the keys of an inline table `{ a = 1, b = { c = 2 } }` under `path`.
fn inline_table(path: &str, value: &str, line_no: usize, out: &mut Vec<(String, usize)>) {
    let Some(inner) = value.strip_prefix('{') else {
        return;
    };
    // Split at top-level commas up to the matching `}`.
    let mut depth = 0;
    let mut quote: Option<char> = None;
    let mut start = 0;
    let mut items = Vec::new();
    for (i, c) in inner.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' if depth > 0 => depth -= 1,
                '}' => {
                    items.push(&inner[start..i]);
                    break;
                }
                ',' if depth == 0 => {
                    items.push(&inner[start..i]);
                    start = i + 1;
                }
                _ => {}
            },
        }
    }
    for item in items {
        if let Some((k, v)) = split_pair(item) {
            let p = child(path, &join_key(k));
            out.push((p.clone(), line_no));
            let v = v.trim();
            if v.starts_with('{') {
                inline_table(&p, v, line_no, out);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = r#"# top comment
[camera]
backend = "replay"  # trailing = comment
path = "a#b"

[gpio.outputs]
ok = { offset = 23, pulse-ms = 200 }
fault = { offset = 25, active-low = true }

[[parts]]
name = "a"
roi = [
  1, 2,
  3, 4 ]
bank = "a.bank"

[[parts]]
name = "b"
bank = "b.bank"
"#;

    #[test]
    fn finds_keys_in_tables_inline_tables_and_arrays_of_tables() {
        assert_eq!(line_of(DOC, "camera.backend"), Some(3));
        assert_eq!(line_of(DOC, "camera.path"), Some(4));
        assert_eq!(line_of(DOC, "gpio.outputs.ok.pulse-ms"), Some(7));
        assert_eq!(line_of(DOC, "gpio.outputs.fault.active-low"), Some(8));
        assert_eq!(line_of(DOC, "parts[0].bank"), Some(15));
        assert_eq!(line_of(DOC, "parts[1].bank"), Some(19));
        // A missing key is reported at its nearest parent.
        assert_eq!(line_of(DOC, "parts[1].mesh"), Some(17));
        assert_eq!(line_of(DOC, "gpio.outputs.busy.offset"), Some(6));
        assert_eq!(line_of(DOC, "journal.path"), None);
    }

    #[test]
    fn names_the_key_on_a_line() {
        assert_eq!(
            key_at(DOC, 7, Some("pulse-ms")).as_deref(),
            Some("gpio.outputs.ok.pulse-ms")
        );
        assert_eq!(
            key_at(DOC, 7, None).as_deref(),
            Some("gpio.outputs.ok.pulse-ms")
        );
        assert_eq!(key_at(DOC, 13, None), None, "inside a multi-line array");
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
    }
}
