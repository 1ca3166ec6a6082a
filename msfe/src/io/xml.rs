//! Small helpers over roxmltree for OpenSim's XML: child lookup, typed values and errors
//! that name the file and the line.

use std::path::{Path, PathBuf};

use roxmltree::{Document, Node};

use crate::{MsfeError, Result};

/// A parsed XML file and its path, for errors.
pub struct XmlFile<'a> {
    pub path: PathBuf,
    pub doc: &'a Document<'a>,
}

impl<'a> XmlFile<'a> {
    pub fn new(path: &Path, doc: &'a Document<'a>) -> Self {
        XmlFile {
            path: path.to_path_buf(),
            doc,
        }
    }

    /// 1-based line of a node.
    pub fn line(&self, node: Node) -> usize {
        self.doc.text_pos_at(node.range().start).row as usize
    }

    pub fn err(&self, node: Node, message: impl Into<String>) -> MsfeError {
        MsfeError::Parse {
            path: self.path.clone(),
            line: self.line(node),
            message: message.into(),
        }
    }

    pub fn unsupported(&self, node: Node) -> MsfeError {
        MsfeError::Unsupported {
            path: self.path.clone(),
            line: self.line(node),
            kind: node.tag_name().name().to_string(),
            name: node.attribute("name").unwrap_or("").to_string(),
        }
    }

    /// Text of child `tag`, trimmed, if present and non-empty.
    pub fn text<'b>(&self, node: Node<'b, 'b>, tag: &str) -> Option<&'b str> {
        child(node, tag)
            .and_then(|c| c.text())
            .map(str::trim)
            .filter(|s| !s.is_empty())
    }

    /// Required text of child `tag`.
    pub fn req_text<'b>(&self, node: Node<'b, 'b>, tag: &str) -> Result<&'b str> {
        self.text(node, tag).ok_or_else(|| {
            self.err(
                node,
                format!(
                    "<{}> '{}' lacks <{tag}>",
                    node.tag_name().name(),
                    node.attribute("name").unwrap_or("")
                ),
            )
        })
    }

    /// Parses a real number as OpenSim writes it (also `inf`, `-Inf`, `NaN` is refused).
    pub fn parse_f64(&self, node: Node, s: &str) -> Result<f64> {
        parse_real(s).ok_or_else(|| self.err(node, format!("expected a number, found '{s}'")))
    }

    /// Optional number in child `tag`.
    pub fn f64_opt(&self, node: Node, tag: &str) -> Result<Option<f64>> {
        match self.text(node, tag) {
            Some(s) => {
                let c = child(node, tag).unwrap_or(node);
                self.parse_f64(c, s).map(Some)
            }
            None => Ok(None),
        }
    }

    /// Number in child `tag`, or `default`.
    pub fn f64_or(&self, node: Node, tag: &str, default: f64) -> Result<f64> {
        Ok(self.f64_opt(node, tag)?.unwrap_or(default))
    }

    /// Whitespace-separated numbers in child `tag`.
    pub fn vec_opt(&self, node: Node, tag: &str) -> Result<Option<Vec<f64>>> {
        match self.text(node, tag) {
            Some(s) => {
                let c = child(node, tag).unwrap_or(node);
                s.split_whitespace()
                    .map(|w| self.parse_f64(c, w))
                    .collect::<Result<Vec<f64>>>()
                    .map(Some)
            }
            None => Ok(None),
        }
    }

    /// Exactly `N` numbers in child `tag`, or `default` when absent.
    pub fn arr_or<const N: usize>(
        &self,
        node: Node,
        tag: &str,
        default: [f64; N],
    ) -> Result<[f64; N]> {
        match self.vec_opt(node, tag)? {
            None => Ok(default),
            Some(v) => v.as_slice().try_into().map_err(|_| {
                self.err(
                    child(node, tag).unwrap_or(node),
                    format!("<{tag}> needs {N} numbers, found {}", v.len()),
                )
            }),
        }
    }

    pub fn bool_or(&self, node: Node, tag: &str, default: bool) -> Result<bool> {
        match self.text(node, tag) {
            None => Ok(default),
            Some(s) => parse_bool(s).ok_or_else(|| {
                self.err(
                    child(node, tag).unwrap_or(node),
                    format!("<{tag}>: expected true or false, found '{s}'"),
                )
            }),
        }
    }
}

/// OpenSim's number syntax, including `inf`/`Inf`/`-Infinity`. NaN is refused.
pub fn parse_real(s: &str) -> Option<f64> {
    let t = s.trim();
    if let Ok(v) = t.parse::<f64>() {
        return (!v.is_nan()).then_some(v);
    }
    let v = match t.to_ascii_lowercase().as_str() {
        "inf" | "+inf" | "infinity" | "+infinity" => f64::INFINITY,
        "-inf" | "-infinity" => f64::NEG_INFINITY,
        _ => t.parse::<f64>().ok()?,
    };
    (!v.is_nan()).then_some(v)
}

pub fn parse_bool(s: &str) -> Option<bool> {
    match s.trim().to_ascii_lowercase().as_str() {
        "true" | "1" | "yes" => Some(true),
        "false" | "0" | "no" => Some(false),
        _ => None,
    }
}

/// First child element with tag `tag`.
pub fn child<'a, 'b>(node: Node<'a, 'b>, tag: &str) -> Option<Node<'a, 'b>> {
    node.children()
        .find(|c| c.is_element() && c.tag_name().name() == tag)
}

/// Child elements of `node`.
pub fn elements<'a, 'b>(node: Node<'a, 'b>) -> impl Iterator<Item = Node<'a, 'b>> {
    node.children().filter(|c| c.is_element())
}

/// The elements of an OpenSim set: `<Tag><objects>…</objects></Tag>` (or the elements
/// directly under `<Tag>` in newer list properties).
pub fn set_members<'a, 'b>(node: Node<'a, 'b>, tag: &str) -> Vec<Node<'a, 'b>> {
    match child(node, tag) {
        None => Vec::new(),
        Some(s) => match child(s, "objects") {
            Some(o) => elements(o).collect(),
            None => elements(s)
                .filter(|e| e.tag_name().name() != "groups")
                .collect(),
        },
    }
}

/// Reads a file to a string, with the path in the error.
pub fn read_to_string(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| MsfeError::io(path, e))
}

/// Parses XML text, with the path in the error.
pub fn parse<'a>(path: &Path, text: &'a str) -> Result<Document<'a>> {
    Document::parse(text).map_err(|e| MsfeError::Xml {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// The last component of an OpenSim component path (`/bodyset/femur_r` → `femur_r`).
pub fn path_leaf(s: &str) -> &str {
    s.trim()
        .trim_end_matches('/')
        .rsplit('/')
        .next()
        .unwrap_or(s)
}
