//! A burn module's float parameters as loss-term parameters, so the avatar trainer can train a network (the
//! generator, the refiner) with the gradients of its own backward.
//!
//! [`module_parameters`] flattens every float parameter of a module, in the module's visiting order, into a
//! `[1, n]` [`TermParameter`] named `<prefix>/<state_dict name>` (or `<prefix>/<index>` for a parameter without a
//! name; the order is fixed by the module's structure, so checkpoints restore them in any process). [`with_parameters`] rebuilds the module with this
//! iteration's autodiff leaves in place of its parameters, so a forward pass through it reaches the leaves.

use std::collections::HashMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;

use crate::avatar::optim::ParamGroup;
use crate::avatar::terms::{LrSchedule, TermParameter};

/// Where a module's parameters sit among a term's parameters.
#[derive(Debug, Clone)]
pub struct ModuleLayout {
    /// Parameter ids in visiting order.
    pub ids: Vec<ParamId>,
    /// Index of the first one among the term's parameters.
    pub offset: usize,
}

struct Collect<'a> {
    prefix: String,
    names: &'a HashMap<ParamId, String>,
    schedule: LrSchedule,
    found: Vec<(ParamId, TermParameter)>,
}

impl ModuleVisitor for Collect<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val().inner();
        let n: usize = value.dims().iter().product();
        let name = match self.names.get(&param.id) {
            Some(n) => format!("{}/{n}", self.prefix),
            None => format!("{}/{:03}", self.prefix, self.found.len()),
        };
        let group = ParamGroup::new(name, value.reshape([1, n]));
        self.found.push((param.id, TermParameter { group, schedule: self.schedule }));
    }
}

/// Every float parameter of `module` (named by `names` where it has one) as a term parameter on `schedule`,
/// appended to `params`; returns their layout.
pub fn module_parameters<M: Module>(
    module: &M,
    prefix: &str,
    names: &HashMap<ParamId, String>,
    schedule: LrSchedule,
    params: &mut Vec<TermParameter>,
) -> ModuleLayout {
    let mut collect = Collect { prefix: prefix.to_string(), names, schedule, found: Vec::new() };
    module.visit(&mut collect);
    let offset = params.len();
    let ids = collect.found.iter().map(|(id, _)| *id).collect();
    params.extend(collect.found.into_iter().map(|(_, p)| p));
    ModuleLayout { ids, offset }
}

struct Substitute<'a> {
    by_id: HashMap<ParamId, &'a Tensor<2>>,
}

impl ModuleMapper for Substitute<'_> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        match self.by_id.get(&param.id) {
            Some(leaf) => {
                let shape: [usize; D] = param.val().dims();
                Param::initialized(param.id, (*leaf).clone().reshape(shape))
            }
            None => param,
        }
    }
}

/// `module` with its parameters replaced by `leaves[layout.offset..]` (this iteration's autodiff leaves).
pub fn with_parameters<M: Module>(module: &M, layout: &ModuleLayout, leaves: &[Tensor<2>]) -> M {
    let by_id = layout.ids.iter().zip(&leaves[layout.offset..layout.offset + layout.ids.len()]).map(|(id, t)| (*id, t));
    module.clone().map(&mut Substitute { by_id: by_id.collect() })
}

/// `module` with the trained values of `params` in place of its parameters (a module on an autodiff device, for
/// writing it out or rendering with it after training).
pub fn store_parameters<M: Module>(module: &M, layout: &ModuleLayout, params: &[TermParameter]) -> M {
    let values: Vec<Tensor<2>> = params.iter().map(|p| p.group.value.clone().autodiff()).collect();
    with_parameters(module, layout, &values)
}
