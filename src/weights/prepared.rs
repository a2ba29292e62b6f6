//! Weights as the ops read them: each graph weight tensor is a stored weight through its
//! [`crate::model::Transform`] (MODEL.md section 13 layouts turned into the ops' layouts),
//! prepared once per model and shared by both backends.

use crate::error::{Error, Result};
use crate::model::Graph;
use crate::tensors::Array;
use crate::weights::Weights;
use std::collections::HashMap;

/// The transformed weights of a model, by graph tensor name.
#[derive(Debug, Default)]
pub(crate) struct PreparedWeights {
    pub by_name: HashMap<String, Array>,
}

impl PreparedWeights {
    /// The transformed weights of `graph` (any batch size: weights do not depend on it).
    pub fn new(graph: &Graph, weights: &Weights) -> Self {
        let by_name = crate::model::prepare::weights(graph, weights)
            .into_iter()
            .map(|(id, a)| (graph.tensor(id).name.clone(), a))
            .collect();
        PreparedWeights { by_name }
    }

    /// The prepared weight `name`, or an [`Error::Weight`] naming it.
    pub fn get(&self, name: &str) -> Result<&Array> {
        self.by_name.get(name).ok_or_else(|| Error::weight(name, "is not among the model's prepared weights"))
    }
}
