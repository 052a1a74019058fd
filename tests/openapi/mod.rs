//! The parts of the committed openapi.yaml that the tests hold the code to: its
//! operations with their documented statuses, and the properties of its schemas and
//! their enums.
// Each test crate that includes this module uses a part of it.
#![allow(dead_code)]

use std::collections::BTreeMap;

use serde::de::IgnoredAny;
use serde::Deserialize;

pub const COMMITTED: &str = include_str!("../../openapi.yaml");

#[derive(Deserialize)]
pub struct Document {
    paths: BTreeMap<String, PathItem>,
    components: Components,
}

/// The API has GET, POST and DELETE operations only; another method, or anything else at
/// the level of a path, fails parsing rather than escaping the routing check.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PathItem {
    get: Option<Operation>,
    post: Option<Operation>,
    delete: Option<Operation>,
}

#[derive(Deserialize)]
pub struct Operation {
    /// Documented status codes, as the keys of `responses`.
    responses: BTreeMap<String, IgnoredAny>,
}

impl Operation {
    pub fn documents(&self, status: u16) -> bool {
        self.responses.contains_key(&status.to_string())
    }
}

#[derive(Deserialize)]
struct Components {
    schemas: BTreeMap<String, Schema>,
}

#[derive(Deserialize)]
struct Schema {
    #[serde(default)]
    properties: BTreeMap<String, Property>,
}

#[derive(Deserialize)]
struct Property {
    #[serde(default, rename = "enum")]
    values: Vec<String>,
    /// An inline object's own properties.
    #[serde(default)]
    properties: BTreeMap<String, Property>,
}

impl Document {
    pub fn committed() -> Document {
        serde_norway::from_str(COMMITTED).expect("openapi.yaml parses")
    }

    /// (method, path template, operation) of every documented operation.
    pub fn operations(&self) -> Vec<(&'static str, &str, &Operation)> {
        let mut ops = Vec::new();
        for (path, item) in &self.paths {
            for (method, op) in [
                ("GET", &item.get),
                ("POST", &item.post),
                ("DELETE", &item.delete),
            ] {
                if let Some(op) = op {
                    ops.push((method, path.as_str(), op));
                }
            }
        }
        ops
    }

    /// The property names of a schema under `components/schemas`, sorted.
    pub fn properties(&self, schema: &str) -> Vec<String> {
        let schema = self
            .components
            .schemas
            .get(schema)
            .unwrap_or_else(|| panic!("no schema {schema}"));
        schema.properties.keys().cloned().collect()
    }

    /// The `enum` of a property nested in a schema's inline objects, by its path of
    /// property names (empty when it has none).
    pub fn nested_enum(&self, schema: &str, path: &[&str]) -> Vec<String> {
        let mut properties = &self.components.schemas[schema].properties;
        let mut values = Vec::new();
        for name in path {
            let Some(p) = properties.get(*name) else {
                return Vec::new();
            };
            values = p.values.clone();
            properties = &p.properties;
        }
        values
    }

    /// The `enum` of one property of a schema (empty when it has none).
    pub fn property_enum(&self, schema: &str, property: &str) -> Vec<String> {
        self.components.schemas[schema]
            .properties
            .get(property)
            .map(|p| p.values.clone())
            .unwrap_or_default()
    }
}
