//! `ros2msg` schema text generated from a type's `serde::Serialize` impl.
//!
//! The CDR body of a message is produced by the same `Serialize` impl
//! (see [`crate::cdr`]), so walking it once with this serializer yields a
//! `.msg` definition whose field order, names and types match the bytes by
//! construction: a field added to a sample struct shows up in both at once.
//!
//! Mapping: Rust primitives → ROS primitives (`f64` → `float64`, …),
//! `[T; N]` → `T[N]` (nested fixed arrays are flattened, which is the same
//! byte layout in CDR), `&str`/`String` → `string`, sequences → `T[]`,
//! unit enum variants → `uint32` (cdr-encoding writes the variant index),
//! nested structs → a dependency `MSG: <package>/<Name>` block (a struct
//! renamed to `pkg/Name` with serde keeps that package, which is how the
//! standard ROS 2 types in [`crate::ros2`] name themselves).

use serde::ser::{self, Serialize};
use std::fmt::{self, Write as _};

/// Separator line between the definitions of a concatenated ros2msg schema
/// (80 `=` as rosbag2 writes it; readers accept any run of ≥ 3).
pub const SEPARATOR: &str =
    "================================================================================";

/// Why a type has no ros2msg definition.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MsgDefError {
    /// A field whose Rust type has no ROS 2 equivalent.
    #[error("type {type_name}: field `{field}`: {problem}")]
    Unsupported {
        /// Serde name of the struct holding the field.
        type_name: String,
        /// Name of the offending field (`<root>` for the top-level value).
        field: String,
        /// What is unsupported, and what to use instead where there is an alternative.
        problem: String,
    },
    /// The top-level value is not a struct; holds the type found, debug-formatted.
    #[error("the top-level value is not a struct (got {0})")]
    NotAStruct(String),
    /// Two nested structs share a name but differ in fields; holds the name.
    #[error("two different definitions named `{0}`")]
    Conflict(String),
    /// An error raised by a type's own `Serialize` impl.
    #[error("{0}")]
    Custom(String),
}

impl ser::Error for MsgDefError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        MsgDefError::Custom(msg.to_string())
    }
}

/// A field's ROS type.
#[derive(Debug, Clone, PartialEq)]
pub enum FieldType {
    /// A ROS primitive type, by its ROS name (`float64`, `uint32`, …).
    Primitive(&'static str),
    /// The ROS `string` type (from `&str` and `String`).
    String,
    /// A nested message type.
    Struct(StructDef),
    /// Fixed-size array `T[N]`: element type and length.
    Array(Box<FieldType>, usize),
    /// Unbounded sequence `T[]` of the element type.
    Sequence(Box<FieldType>),
}

/// A message type: its name and its fields in serialization order.
#[derive(Debug, Clone, PartialEq)]
pub struct StructDef {
    /// Serde name: bare (joined to the package when rendered) or `pkg/Name`.
    pub name: &'static str,
    /// Field names and types, in serialization (and so CDR) order.
    pub fields: Vec<(&'static str, FieldType)>,
}

impl FieldType {
    fn render(&self, package: &str, out: &mut String) {
        match self {
            FieldType::Primitive(p) => out.push_str(p),
            FieldType::String => out.push_str("string"),
            FieldType::Struct(s) => out.push_str(&qualified(package, s.name)),
            FieldType::Array(elem, n) => {
                elem.render(package, out);
                let _ = write!(out, "[{n}]");
            }
            FieldType::Sequence(elem) => {
                elem.render(package, out);
                out.push_str("[]");
            }
        }
    }

    fn collect_structs<'a>(&'a self, into: &mut Vec<&'a StructDef>) -> Result<(), MsgDefError> {
        match self {
            FieldType::Struct(s) => {
                if let Some(known) = into.iter().find(|k| k.name == s.name) {
                    if *known != s {
                        return Err(MsgDefError::Conflict(s.name.to_string()));
                    }
                    return Ok(());
                }
                into.push(s);
                for (_, f) in &s.fields {
                    f.collect_structs(into)?;
                }
                Ok(())
            }
            FieldType::Array(e, _) | FieldType::Sequence(e) => e.collect_structs(into),
            FieldType::Primitive(_) | FieldType::String => Ok(()),
        }
    }
}

/// The structure of `value`'s type as seen through its `Serialize` impl.
pub fn describe<T: Serialize + ?Sized>(value: &T) -> Result<StructDef, MsgDefError> {
    match value.serialize(TypeOf { field: "<root>" })? {
        FieldType::Struct(s) => Ok(s),
        other => Err(MsgDefError::NotAStruct(format!("{other:?}"))),
    }
}

/// Full ros2msg schema text (main definition, then every nested struct as a
/// `MSG: <package>/<Name>` block) for `value`'s type.
pub fn definition_text<T: Serialize + ?Sized>(
    package: &str,
    value: &T,
) -> Result<String, MsgDefError> {
    let root = describe(value)?;
    let mut deps = Vec::new();
    for (_, f) in &root.fields {
        f.collect_structs(&mut deps)?;
    }
    let mut out = String::new();
    render_fields(package, &root, &mut out);
    for dep in deps {
        let _ = writeln!(out, "{SEPARATOR}\nMSG: {}", qualified(package, dep.name));
        render_fields(package, dep, &mut out);
    }
    Ok(out)
}

/// A struct's ROS name: names that already carry a package (`serde(rename =
/// "std_msgs/Header")`) stay as they are, others join `package`.
fn qualified(package: &str, name: &str) -> String {
    if name.contains('/') {
        name.to_string()
    } else {
        format!("{package}/{name}")
    }
}

fn render_fields(package: &str, def: &StructDef, out: &mut String) {
    for (name, ty) in &def.fields {
        ty.render(package, out);
        let _ = writeln!(out, " {name}");
    }
}

/// Serializer whose output is the type of the serialized value.
#[derive(Clone, Copy)]
struct TypeOf {
    field: &'static str,
}

impl TypeOf {
    fn unsupported(self, problem: &str) -> MsgDefError {
        MsgDefError::Unsupported {
            type_name: String::new(),
            field: self.field.to_string(),
            problem: problem.to_string(),
        }
    }
}

macro_rules! primitive {
    ($($fn:ident: $t:ty => $ros:literal),* $(,)?) => {
        $(fn $fn(self, _v: $t) -> Result<FieldType, MsgDefError> {
            Ok(FieldType::Primitive($ros))
        })*
    };
}

impl ser::Serializer for TypeOf {
    type Ok = FieldType;
    type Error = MsgDefError;
    type SerializeSeq = Elements;
    type SerializeTuple = Elements;
    type SerializeTupleStruct = Elements;
    type SerializeTupleVariant = ser::Impossible<FieldType, MsgDefError>;
    type SerializeMap = ser::Impossible<FieldType, MsgDefError>;
    type SerializeStruct = Fields;
    type SerializeStructVariant = ser::Impossible<FieldType, MsgDefError>;

    primitive! {
        serialize_bool: bool => "bool",
        serialize_i8: i8 => "int8",
        serialize_i16: i16 => "int16",
        serialize_i32: i32 => "int32",
        serialize_i64: i64 => "int64",
        serialize_u8: u8 => "uint8",
        serialize_u16: u16 => "uint16",
        serialize_u32: u32 => "uint32",
        serialize_u64: u64 => "uint64",
        serialize_f32: f32 => "float32",
        serialize_f64: f64 => "float64",
    }

    fn serialize_char(self, _v: char) -> Result<FieldType, MsgDefError> {
        Err(self.unsupported("char has no ROS 2 equivalent; use u8 or a string"))
    }
    fn serialize_str(self, _v: &str) -> Result<FieldType, MsgDefError> {
        Ok(FieldType::String)
    }
    fn serialize_bytes(self, _v: &[u8]) -> Result<FieldType, MsgDefError> {
        Ok(FieldType::Sequence(Box::new(FieldType::Primitive("uint8"))))
    }
    fn serialize_none(self) -> Result<FieldType, MsgDefError> {
        Err(self.unsupported("Option has no fixed ROS 2 layout"))
    }
    fn serialize_some<T: Serialize + ?Sized>(self, _v: &T) -> Result<FieldType, MsgDefError> {
        Err(self.unsupported("Option has no fixed ROS 2 layout"))
    }
    fn serialize_unit(self) -> Result<FieldType, MsgDefError> {
        Err(self.unsupported("unit has no ROS 2 equivalent"))
    }
    fn serialize_unit_struct(self, _name: &'static str) -> Result<FieldType, MsgDefError> {
        Err(self.unsupported("empty struct has no ROS 2 equivalent"))
    }
    fn serialize_unit_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
    ) -> Result<FieldType, MsgDefError> {
        Ok(FieldType::Primitive("uint32"))
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _name: &'static str,
        value: &T,
    ) -> Result<FieldType, MsgDefError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _value: &T,
    ) -> Result<FieldType, MsgDefError> {
        Err(self.unsupported("enum with data has no ROS 2 equivalent"))
    }
    fn serialize_seq(self, _len: Option<usize>) -> Result<Elements, MsgDefError> {
        Ok(Elements::new(self.field, None))
    }
    fn serialize_tuple(self, len: usize) -> Result<Elements, MsgDefError> {
        Ok(Elements::new(self.field, Some(len)))
    }
    fn serialize_tuple_struct(
        self,
        _name: &'static str,
        len: usize,
    ) -> Result<Elements, MsgDefError> {
        Ok(Elements::new(self.field, Some(len)))
    }
    fn serialize_tuple_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self::SerializeTupleVariant, MsgDefError> {
        Err(self.unsupported("enum with data has no ROS 2 equivalent"))
    }
    fn serialize_map(self, _len: Option<usize>) -> Result<Self::SerializeMap, MsgDefError> {
        Err(self.unsupported("maps have no ROS 2 equivalent"))
    }
    fn serialize_struct(self, name: &'static str, len: usize) -> Result<Fields, MsgDefError> {
        Ok(Fields {
            def: StructDef {
                name,
                fields: Vec::with_capacity(len),
            },
        })
    }
    fn serialize_struct_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self::SerializeStructVariant, MsgDefError> {
        Err(self.unsupported("enum with data has no ROS 2 equivalent"))
    }
}

/// Elements of an array (`fixed = Some(n)`) or sequence: all must share one type.
struct Elements {
    field: &'static str,
    fixed: Option<usize>,
    elem: Option<FieldType>,
    count: usize,
}

impl Elements {
    fn new(field: &'static str, fixed: Option<usize>) -> Self {
        Elements {
            field,
            fixed,
            elem: None,
            count: 0,
        }
    }

    fn push<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), MsgDefError> {
        let t = v.serialize(TypeOf { field: self.field })?;
        match &self.elem {
            None => self.elem = Some(t),
            Some(known) if *known == t => {}
            Some(_) => {
                return Err(TypeOf { field: self.field }
                    .unsupported("array elements of different types (a tuple?)"));
            }
        }
        self.count += 1;
        Ok(())
    }

    fn finish(self) -> Result<FieldType, MsgDefError> {
        let field = self.field;
        let Some(elem) = self.elem else {
            return Err(TypeOf { field }.unsupported(
                "empty array/sequence: its element type cannot be seen (describe a sample with one element)",
            ));
        };
        match self.fixed {
            // CDR writes nested fixed arrays as one contiguous run without
            // lengths, exactly like a flat `T[n*m]`, and ROS has no 2-D arrays.
            Some(n) => Ok(match elem {
                FieldType::Array(inner, m) => FieldType::Array(inner, n * m),
                other => FieldType::Array(Box::new(other), n),
            }),
            None => {
                match elem {
                    FieldType::Sequence(_) => Err(TypeOf { field }
                        .unsupported("sequence of sequences has no ROS 2 equivalent")),
                    other => Ok(FieldType::Sequence(Box::new(other))),
                }
            }
        }
    }
}

impl ser::SerializeSeq for Elements {
    type Ok = FieldType;
    type Error = MsgDefError;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), MsgDefError> {
        self.push(v)
    }
    fn end(self) -> Result<FieldType, MsgDefError> {
        self.finish()
    }
}

impl ser::SerializeTuple for Elements {
    type Ok = FieldType;
    type Error = MsgDefError;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), MsgDefError> {
        self.push(v)
    }
    fn end(self) -> Result<FieldType, MsgDefError> {
        self.finish()
    }
}

impl ser::SerializeTupleStruct for Elements {
    type Ok = FieldType;
    type Error = MsgDefError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), MsgDefError> {
        self.push(v)
    }
    fn end(self) -> Result<FieldType, MsgDefError> {
        self.finish()
    }
}

struct Fields {
    def: StructDef,
}

impl ser::SerializeStruct for Fields {
    type Ok = FieldType;
    type Error = MsgDefError;
    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), MsgDefError> {
        let t = value
            .serialize(TypeOf { field: key })
            .map_err(|e| match e {
                MsgDefError::Unsupported {
                    type_name,
                    field,
                    problem,
                } if type_name.is_empty() => MsgDefError::Unsupported {
                    type_name: self.def.name.to_string(),
                    field,
                    problem,
                },
                other => other,
            })?;
        self.def.fields.push((key, t));
        Ok(())
    }
    fn end(self) -> Result<FieldType, MsgDefError> {
        Ok(FieldType::Struct(self.def))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;

    #[derive(Serialize, Default)]
    struct Stamp {
        seq: u64,
        tick: u64,
    }

    #[derive(Serialize, Default)]
    struct Sample {
        header: Stamp,
        q: [f64; 6],
        m: [[f64; 3]; 3],
        ok: bool,
        mode: u32,
        text: String,
        pair: [Stamp; 2],
    }

    #[test]
    fn nested_struct_becomes_dependency_and_arrays_flatten() {
        let text = definition_text("reflex_msgs", &Sample::default()).unwrap();
        let expected = format!(
            "reflex_msgs/Stamp header\nfloat64[6] q\nfloat64[9] m\nbool ok\nuint32 mode\n\
             string text\nreflex_msgs/Stamp[2] pair\n{SEPARATOR}\nMSG: reflex_msgs/Stamp\n\
             uint64 seq\nuint64 tick\n"
        );
        assert_eq!(text, expected);
    }

    #[test]
    fn unsupported_field_is_named() {
        #[derive(Serialize)]
        struct Bad {
            maybe: Option<u32>,
        }
        let err = definition_text("p", &Bad { maybe: None }).unwrap_err();
        assert!(
            matches!(&err, MsgDefError::Unsupported { type_name, field, .. }
                if type_name == "Bad" && field == "maybe"),
            "{err}"
        );
    }

    #[test]
    fn empty_sequence_is_an_error_not_a_guess() {
        #[derive(Serialize)]
        struct S {
            v: Vec<f64>,
        }
        assert!(definition_text("p", &S { v: vec![] }).is_err());
        assert_eq!(
            definition_text("p", &S { v: vec![1.0] }).unwrap(),
            "float64[] v\n"
        );
    }
}
