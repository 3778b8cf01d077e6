//! Between byte offsets and key paths (`a.b[2].c`) of a TOML document, through
//! toml's spanned document tree.

use std::ops::Range;

use toml::Spanned;
use toml::de::{DeTable, DeValue};

fn contains(span: &Range<usize>, offset: usize) -> bool {
    span.start <= offset && offset < span.end.max(span.start + 1)
}

/// The deepest key whose key or value span holds `offset`, as `a.b[2].c`.
pub(crate) fn key_path_at(table: &DeTable<'_>, offset: usize) -> Option<String> {
    let mut path = String::new();
    walk_table(table, offset, &mut path).then_some(path)
}

fn push_key(path: &mut String, key: &str) {
    if !path.is_empty() {
        path.push('.');
    }
    path.push_str(key);
}

fn walk_table(table: &DeTable<'_>, offset: usize, path: &mut String) -> bool {
    for (key, value) in table.iter() {
        let before = path.len();
        push_key(path, key.get_ref());
        if contains(&key.span(), offset) {
            return true;
        }
        if walk_value(value, offset, path) || contains(&value.span(), offset) {
            return true;
        }
        path.truncate(before);
    }
    false
}

fn walk_value(value: &Spanned<DeValue<'_>>, offset: usize, path: &mut String) -> bool {
    match value.get_ref() {
        DeValue::Table(t) => walk_table(t, offset, path),
        DeValue::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                let before = path.len();
                path.push_str(&format!("[{i}]"));
                if walk_value(item, offset, path) || contains(&item.span(), offset) {
                    return true;
                }
                path.truncate(before);
            }
            false
        }
        _ => false,
    }
}

/// One step of a key path.
#[derive(Debug, PartialEq)]
enum Step<'k> {
    Key(&'k str),
    Index(usize),
}

/// `a.b[2].c` → `[Key(a), Key(b), Index(2), Key(c)]`; `None` when malformed.
fn steps(path: &str) -> Option<Vec<Step<'_>>> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let (name, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if !name.is_empty() {
            out.push(Step::Key(name));
        }
        while let Some(stripped) = rest.strip_prefix('[') {
            let close = stripped.find(']')?;
            out.push(Step::Index(stripped[..close].parse().ok()?));
            rest = &stripped[close + 1..];
        }
        if !rest.is_empty() {
            return None;
        }
    }
    Some(out)
}

/// Byte span of `path` in the document: the key's own span for a key, the
/// item's for an index. A path that leaves the document (a key that was
/// omitted and defaulted) gives the span of its deepest present ancestor.
pub(crate) fn span_of(table: &DeTable<'_>, path: &str) -> Option<Range<usize>> {
    let steps = steps(path)?;
    let mut found: Option<Range<usize>> = None;
    let mut table = Some(table);
    let mut value: Option<&Spanned<DeValue<'_>>> = None;
    for step in steps {
        match step {
            Step::Key(name) => {
                let t = match value {
                    None => table?,
                    Some(v) => match v.get_ref() {
                        DeValue::Table(t) => t,
                        _ => break,
                    },
                };
                let Some((key, v)) = t.iter().find(|(k, _)| k.get_ref() == name) else {
                    break;
                };
                found = Some(key.span());
                value = Some(v);
                table = None;
            }
            Step::Index(i) => {
                let Some(DeValue::Array(items)) = value.map(Spanned::get_ref) else {
                    break;
                };
                let Some(item) = items.get(i) else {
                    break;
                };
                found = Some(item.span());
                value = Some(item);
            }
        }
    }
    found
}

/// 1-based line of byte `offset` in `text`.
pub(crate) fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_split_keys_and_indices() {
        assert_eq!(
            steps("a.b[2].c").unwrap(),
            vec![
                Step::Key("a"),
                Step::Key("b"),
                Step::Index(2),
                Step::Key("c")
            ]
        );
        assert_eq!(
            steps("[1][2]").unwrap(),
            vec![Step::Index(1), Step::Index(2)]
        );
        assert!(steps("a[x]").is_none());
    }
}
