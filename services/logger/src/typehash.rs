//! RIHS01 type hashes (ROS 2 REP 2011), the ros2 profile's `topic_type_hash`,
//! computed from a recorded schema's `ros2msg` text.
//!
//! The hash is SHA-256 over a JSON rendering of the type description: the
//! main type's name and fields, then every referenced type sorted by name;
//! each field `{"name", "type": {"type_id", "capacity", "string_capacity",
//! "nested_type_name"}}`. Default values and constants are not part of it,
//! so `float64 w 1` in Quaternion hashes like `float64 w`. The JSON is what
//! Python's `json.dumps(…, separators=(", ", ": "))` prints, which is what
//! `rosidl` hashes; the tests pin the official hashes of standard types.

use sha2::{Digest, Sha256};
use std::fmt::Write as _;

/// Field type ids of `type_description_interfaces/msg/FieldType`.
const NESTED_TYPE: u8 = 1;
const STRING: u8 = 17;
const WSTRING: u8 = 18;
const BOUNDED_STRING: u8 = 21;
const BOUNDED_WSTRING: u8 = 22;
/// Added to an element's id for `T[N]`, `T[<=N]` and `T[]`.
const ARRAY_OFFSET: u8 = 48;
const BOUNDED_SEQUENCE_OFFSET: u8 = 96;
const UNBOUNDED_SEQUENCE_OFFSET: u8 = 144;

fn primitive_id(name: &str) -> Option<u8> {
    Some(match name {
        "int8" => 2,
        "uint8" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "char" => 13,
        "wchar" => 14,
        "bool" => 15,
        "byte" => 16,
        _ => return None,
    })
}

#[derive(Debug, PartialEq)]
struct Field {
    name: String,
    type_id: u8,
    capacity: u64,
    string_capacity: u64,
    nested_type_name: String,
}

#[derive(Debug)]
struct TypeDescription {
    type_name: String,
    fields: Vec<Field>,
}

/// `pkg/Name` → `pkg/msg/Name` (rosidl's full name); names already in that
/// form stay as they are.
fn full_name(name: &str) -> Option<String> {
    match name.split('/').collect::<Vec<_>>()[..] {
        [pkg, msg] if !pkg.is_empty() && !msg.is_empty() => Some(format!("{pkg}/msg/{msg}")),
        [pkg, "msg", msg] if !pkg.is_empty() && !msg.is_empty() => Some(name.to_string()),
        _ => None,
    }
}

/// One field line (`float64[3] position`, `string frame_id`,
/// `float64 w 1`); `None` when the type is not one this parser knows.
/// Constant lines (`uint8 FOO=1`) are `Some(None)`: they are not hashed.
fn parse_field(line: &str) -> Option<Option<Field>> {
    let mut words = line.split_whitespace();
    let ty = words.next()?;
    let rest: String = words.collect::<Vec<_>>().join(" ");
    // `NAME=VALUE` (spaces allowed around `=`) is a constant; an `=` inside
    // a quoted default value is not.
    if rest.split(['"', '\'']).next().unwrap_or("").contains('=') {
        return Some(None);
    }
    let name = rest.split_whitespace().next()?;
    let (element, offset, capacity) = match ty.find('[') {
        None => (ty, 0, 0),
        Some(open) => {
            let inner = ty[open..].strip_prefix('[')?.strip_suffix(']')?;
            let element = &ty[..open];
            if inner.is_empty() {
                (element, UNBOUNDED_SEQUENCE_OFFSET, 0)
            } else if let Some(bound) = inner.strip_prefix("<=") {
                (element, BOUNDED_SEQUENCE_OFFSET, bound.parse().ok()?)
            } else {
                (element, ARRAY_OFFSET, inner.parse().ok()?)
            }
        }
    };
    let (id, string_capacity, nested) = if let Some(id) = primitive_id(element) {
        (id, 0, String::new())
    } else if element == "string" {
        (STRING, 0, String::new())
    } else if element == "wstring" {
        (WSTRING, 0, String::new())
    } else if let Some(bound) = element.strip_prefix("string<=") {
        (BOUNDED_STRING, bound.parse().ok()?, String::new())
    } else if let Some(bound) = element.strip_prefix("wstring<=") {
        (BOUNDED_WSTRING, bound.parse().ok()?, String::new())
    } else {
        (NESTED_TYPE, 0, full_name(element)?)
    };
    Some(Some(Field {
        name: name.to_string(),
        type_id: id + offset,
        capacity,
        string_capacity,
        nested_type_name: nested,
    }))
}

/// The main type and every `MSG:` block of a concatenated ros2msg text.
fn parse(schema_name: &str, text: &str) -> Option<(TypeDescription, Vec<TypeDescription>)> {
    let mut types = vec![TypeDescription {
        type_name: full_name(schema_name)?,
        fields: Vec::new(),
    }];
    for raw in text.lines() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() || (line.len() >= 3 && line.chars().all(|c| c == '=')) {
            continue;
        }
        if let Some(name) = line.strip_prefix("MSG:") {
            types.push(TypeDescription {
                type_name: full_name(name.trim())?,
                fields: Vec::new(),
            });
            continue;
        }
        if let Some(field) = parse_field(line)? {
            types.last_mut()?.fields.push(field);
        }
    }
    let main = types.remove(0);
    let mut referenced: Vec<TypeDescription> = Vec::new();
    for t in types {
        if !referenced.iter().any(|r| r.type_name == t.type_name) {
            referenced.push(t);
        }
    }
    referenced.sort_by(|a, b| a.type_name.cmp(&b.type_name));
    // Every nested type must be described, or the hash would be of another type.
    let described = |n: &str| n == main.type_name || referenced.iter().any(|r| r.type_name == n);
    let all_fields = main
        .fields
        .iter()
        .chain(referenced.iter().flat_map(|r| &r.fields));
    for f in all_fields {
        if !f.nested_type_name.is_empty() && !described(&f.nested_type_name) {
            return None;
        }
    }
    Some((main, referenced))
}

fn render(t: &TypeDescription, out: &mut String) {
    let _ = write!(out, "{{\"type_name\": \"{}\", \"fields\": [", t.type_name);
    for (i, f) in t.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        let _ = write!(
            out,
            "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": {}, \
             \"string_capacity\": {}, \"nested_type_name\": \"{}\"}}}}",
            f.name, f.type_id, f.capacity, f.string_capacity, f.nested_type_name
        );
    }
    out.push_str("]}");
}

/// The RIHS01 hash (`RIHS01_<64 hex>`) of the type `schema_name`
/// (`pkg/msg/Name`) defined by `text`, or `None` when the text holds a
/// construct this parser does not know (no hash is better than a wrong one).
pub fn rihs01(schema_name: &str, text: &str) -> Option<String> {
    let (main, referenced) = parse(schema_name, text)?;
    let mut json = String::from("{\"type_description\": ");
    render(&main, &mut json);
    json.push_str(", \"referenced_type_descriptions\": [");
    for (i, t) in referenced.iter().enumerate() {
        if i > 0 {
            json.push_str(", ");
        }
        render(t, &mut json);
    }
    json.push_str("]}");
    let digest = Sha256::digest(json.as_bytes());
    let mut hash = String::from("RIHS01_");
    for byte in digest {
        let _ = write!(hash, "{byte:02x}");
    }
    Some(hash)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::{self, RosMessage};

    // The official hashes, as rosidl generates them.
    const STRING_HASH: &str =
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
    const CLOCK_HASH: &str =
        "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564";
    #[test]
    fn official_hashes_of_hand_written_definitions() {
        assert_eq!(
            rihs01("std_msgs/msg/String", "string data\n").as_deref(),
            Some(STRING_HASH)
        );
        let clock = "builtin_interfaces/Time clock\n\
                     ================================================================================\n\
                     MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
        assert_eq!(
            rihs01("rosgraph_msgs/msg/Clock", clock).as_deref(),
            Some(CLOCK_HASH)
        );
    }

    fn official<T: RosMessage>(hash: &str) {
        let text = T::schema_text().unwrap();
        assert_eq!(
            rihs01(T::SCHEMA_NAME, &text).as_deref(),
            Some(hash),
            "{}",
            T::SCHEMA_NAME
        );
    }

    #[test]
    fn every_recorded_standard_schema_has_the_official_hash() {
        assert!(
            ros2::PoseStamped::schema_text()
                .unwrap()
                .contains("float64 w 1")
        );
        official::<ros2::PoseStamped>(
            "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
        );
        official::<ros2::WrenchStamped>(
            "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
        );
        official::<ros2::TwistStamped>(
            "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
        );
        official::<ros2::JointState>(
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
        );
        official::<ros2::TfMessage>(
            "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
        );
    }

    #[test]
    fn defaults_constants_and_comments_do_not_change_the_hash() {
        let plain = rihs01("a/msg/B", "float64 x\nuint8[3] v\n").unwrap();
        let decorated = rihs01(
            "a/msg/B",
            "# a comment\nuint8 MODE_A=1\nfloat64 x 0.5 # trailing\nuint8[3] v [1, 2, 3]\n",
        )
        .unwrap();
        assert_eq!(plain, decorated);
        assert_ne!(plain, rihs01("a/msg/B", "float64 x\nuint8[4] v\n").unwrap());
    }

    #[test]
    fn array_and_sequence_ids_follow_field_type() {
        let f = |l: &str| parse_field(l).unwrap().unwrap();
        assert_eq!(
            (f("float64[3] p").type_id, f("float64[3] p").capacity),
            (59, 3)
        );
        assert_eq!(f("float64[] p").type_id, 155);
        assert_eq!(
            (f("int32[<=5] p").type_id, f("int32[<=5] p").capacity),
            (102, 5)
        );
        assert_eq!(f("string<=8 s").string_capacity, 8);
        assert_eq!(f("geometry_msgs/Point[] p").type_id, 145);
        assert_eq!(
            f("geometry_msgs/Point[] p").nested_type_name,
            "geometry_msgs/msg/Point"
        );
    }

    #[test]
    fn an_undescribed_nested_type_or_unknown_token_gives_no_hash() {
        assert_eq!(rihs01("a/msg/B", "geometry_msgs/Point p\n"), None);
        assert_eq!(rihs01("a/msg/B", "float64[x] p\n"), None);
        assert_eq!(rihs01("not-a-type-name", "float64 x\n"), None);
    }
}
