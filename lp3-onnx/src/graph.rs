//! A small builder for ONNX graphs: named constants, nodes in topological order, fresh value
//! names.

use crate::proto::{
    AttributeProto, Dimension, DimensionValue, NodeProto, TensorProto, TensorShapeProto, TensorTypeProto,
    TypeProto, ValueInfoProto, FLOAT, INT64,
};

/// Nodes and constants of a graph under construction.
#[derive(Default)]
pub struct Builder {
    /// Nodes, each after the nodes its inputs come from.
    pub nodes: Vec<NodeProto>,
    /// Constants.
    pub initializers: Vec<TensorProto>,
    next: usize,
}

/// An attribute value.
pub enum Attr {
    /// A float attribute.
    Float(f32),
    /// An int attribute.
    Int(i64),
}

impl Builder {
    fn fresh(&mut self, stem: &str) -> String {
        self.next += 1;
        format!("{stem}_{}", self.next)
    }

    /// A float constant of shape `dims`; returns its name.
    pub fn floats(&mut self, stem: &str, dims: &[usize], values: Vec<f32>) -> String {
        let name = self.fresh(stem);
        self.initializers.push(TensorProto {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: FLOAT,
            float_data: values,
            int64_data: Vec::new(),
            name: name.clone(),
        });
        name
    }

    /// A one-dimensional int64 constant; returns its name.
    pub fn ints(&mut self, stem: &str, values: &[i64]) -> String {
        let name = self.fresh(stem);
        self.initializers.push(TensorProto {
            dims: vec![values.len() as i64],
            data_type: INT64,
            float_data: Vec::new(),
            int64_data: values.to_vec(),
            name: name.clone(),
        });
        name
    }

    /// Appends `op(inputs)` with `attributes`; returns its output's name, `output` if given.
    pub fn node(
        &mut self,
        op: &str,
        inputs: &[&str],
        attributes: &[(&str, Attr)],
        output: Option<&str>,
    ) -> String {
        let out = match output {
            Some(name) => name.to_owned(),
            None => self.fresh(&op.to_lowercase()),
        };
        let attribute = attributes
            .iter()
            .map(|(name, value)| match *value {
                Attr::Float(f) => AttributeProto {
                    name: (*name).to_owned(),
                    f: Some(f),
                    i: None,
                    r#type: 1,
                },
                Attr::Int(i) => AttributeProto {
                    name: (*name).to_owned(),
                    f: None,
                    i: Some(i),
                    r#type: 2,
                },
            })
            .collect();
        let name = self.fresh(&format!("{op}_node"));
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| (*s).to_owned()).collect(),
            output: vec![out.clone()],
            name,
            op_type: op.to_owned(),
            attribute,
        });
        out
    }
}

/// A float tensor value of shape `[batch, width]`, the batch dimension free and named `batch`.
pub fn batch_value(name: &str, width: usize, doc: &str) -> ValueInfoProto {
    let dims = [
        DimensionValue::DimParam("batch".to_owned()),
        DimensionValue::DimValue(width as i64),
    ];
    ValueInfoProto {
        name: name.to_owned(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto {
                    dim: dims.into_iter().map(|v| Dimension { value: Some(v) }).collect(),
                }),
            }),
        }),
        doc_string: doc.to_owned(),
    }
}
