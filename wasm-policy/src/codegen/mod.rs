//! Policy -> WebAssembly, generated directly with wasm-encoder and checked with
//! wasmparser before it is returned.
//!
//! The module imports nothing, owns one fixed-size memory (minimum = maximum, so
//! `memory.grow` can only fail), and keeps the weights in a data segment. Its functions,
//! in the order they are declared (a function only calls functions declared before it):
//! the math of [`math`], the network of [`mlp`], the sampler and heads of [`sampler`],
//! then the ABI's small accessors.

pub mod math;
mod mlp;
mod sampler;

use thiserror::Error;
use wasm_encoder::{
    CodeSection, ConstExpr, CustomSection, DataSection, ExportKind, ExportSection, Function,
    FunctionSection, GlobalSection, GlobalType, InstructionSink, MemArg, MemorySection, MemoryType,
    Module, TypeSection, ValType,
};

use crate::abi::{self, Metadata};
use crate::model::{Head, ModelError, PolicyModel};

#[derive(Debug, Error)]
pub enum CompileError {
    #[error("invalid policy: {0}")]
    Model(#[from] ModelError),
    #[error("metadata: {0}")]
    Metadata(#[from] serde_json::Error),
    #[error("the policy needs {0} bytes of memory, more than a 32-bit module can address")]
    TooLarge(u64),
    #[error("generated module does not validate (a compiler bug): {0}")]
    Invalid(String),
}

const PAGE: u64 = 65536;

/// Byte offsets of everything in the module's memory.
#[derive(Clone, Debug)]
pub(crate) struct Layout {
    pub obs: u32,
    pub action: u32,
    /// Two activation buffers, used in turn by the layers.
    pub buf: [u32; 2],
    /// Scratch for one categorical's weights (f64).
    pub probs: u32,
    /// The f64 means of all observations, then their f64 denominators.
    pub norm: u32,
    /// Each layer's packed weights (see [`mlp::pack`]).
    pub layers: Vec<u32>,
    pub end: u32,
}

impl Layout {
    fn new(m: &PolicyModel, packed: &[Vec<f32>]) -> Result<Self, CompileError> {
        let widest = m
            .layers
            .iter()
            .map(|l| mlp::padded(l.outputs))
            .chain([mlp::padded(m.obs_dim)])
            .max()
            .unwrap_or(0) as u64;
        let bins = match m.head {
            Head::Categorical { bins, .. } => bins as u64,
            _ => 0,
        };
        let mut at: u64 = 16; // address 0 stays unused, so a null pointer reads nothing
        let mut take = |bytes: u64| {
            let start = at;
            at = (at + bytes).div_ceil(16) * 16;
            start
        };
        let obs = take(4 * m.obs_dim as u64);
        let action = take(4 * m.action_dim as u64);
        let buf = [take(4 * widest), take(4 * widest)];
        let probs = take(8 * bins);
        let norm = take(16 * m.obs_dim as u64);
        let layers: Vec<u64> = packed.iter().map(|p| take(4 * p.len() as u64)).collect();
        let end = take(0);
        let fits = |x: u64| u32::try_from(x).map_err(|_| CompileError::TooLarge(end));
        Ok(Self {
            obs: fits(obs)?,
            action: fits(action)?,
            buf: [fits(buf[0])?, fits(buf[1])?],
            probs: fits(probs)?,
            norm: fits(norm)?,
            layers: layers.into_iter().map(fits).collect::<Result<_, _>>()?,
            end: fits(end)?,
        })
    }

    fn pages(&self) -> u64 {
        (self.end as u64).div_ceil(PAGE).max(1)
    }
}

/// Collects types, functions and exports; a function's index is its declaration order.
pub(crate) struct Builder {
    types: TypeSection,
    functions: FunctionSection,
    code: CodeSection,
    exports: ExportSection,
    globals: GlobalSection,
    next_function: u32,
    next_global: u32,
}

impl Builder {
    pub fn new() -> Self {
        Self {
            types: TypeSection::new(),
            functions: FunctionSection::new(),
            code: CodeSection::new(),
            exports: ExportSection::new(),
            globals: GlobalSection::new(),
            next_function: 0,
            next_global: 0,
        }
    }

    /// Adds a function (exported under `export` if given) and returns its index.
    pub fn function(
        &mut self,
        export: Option<&str>,
        params: &[ValType],
        results: &[ValType],
        body: &Function,
    ) -> u32 {
        let index = self.next_function;
        self.types
            .ty()
            .function(params.iter().copied(), results.iter().copied());
        self.functions.function(index);
        self.code.function(body);
        if let Some(name) = export {
            self.exports.export(name, ExportKind::Func, index);
        }
        self.next_function += 1;
        index
    }

    pub fn global(&mut self, ty: ValType, init: &ConstExpr) -> u32 {
        self.globals.global(
            GlobalType {
                val_type: ty,
                mutable: true,
                shared: false,
            },
            init,
        );
        self.next_global += 1;
        self.next_global - 1
    }

    /// The finished module with a fixed memory of `pages`, the data segments and the
    /// custom sections.
    pub fn finish(
        mut self,
        pages: u64,
        data: &[(u32, Vec<u8>)],
        custom: &[(&str, Vec<u8>)],
    ) -> Vec<u8> {
        let mut memories = MemorySection::new();
        memories.memory(MemoryType {
            minimum: pages,
            maximum: Some(pages),
            memory64: false,
            shared: false,
            page_size_log2: None,
        });
        self.exports.export(abi::MEMORY, ExportKind::Memory, 0);
        let mut segments = DataSection::new();
        for (offset, bytes) in data {
            segments.active(
                0,
                &ConstExpr::i32_const(*offset as i32),
                bytes.iter().copied(),
            );
        }
        let mut module = Module::new();
        module
            .section(&self.types)
            .section(&self.functions)
            .section(&memories)
            .section(&self.globals)
            .section(&self.exports)
            .section(&self.code)
            .section(&segments);
        for (name, bytes) in custom {
            module.section(&CustomSection {
                name: (*name).into(),
                data: bytes.as_slice().into(),
            });
        }
        module.finish()
    }
}

/// Memory access at `offset` from the address on the stack, naturally aligned.
pub(crate) fn mem(offset: u32, align_log2: u32) -> MemArg {
    MemArg {
        offset: offset as u64,
        align: align_log2,
        memory_index: 0,
    }
}

pub(crate) fn f32c(s: &mut InstructionSink, v: f32) {
    s.f32_const(v.into());
}

pub(crate) fn v128_splat_f32(s: &mut InstructionSink, v: f32) {
    let bits = v.to_bits() as u128;
    s.v128_const((bits | bits << 32 | bits << 64 | bits << 96) as i128);
}

pub(crate) fn v128_splat_i32(s: &mut InstructionSink, v: i32) {
    let bits = v as u32 as u128;
    s.v128_const((bits | bits << 32 | bits << 64 | bits << 96) as i128);
}

/// Checks a module with wasmparser, with the features the compiler uses (SIMD).
pub(crate) fn validate(bytes: &[u8]) -> Result<(), CompileError> {
    wasmparser::Validator::new_with_features(wasmparser::WasmFeatures::default())
        .validate_all(bytes)
        .map(|_| ())
        .map_err(|e| CompileError::Invalid(e.to_string()))
}

/// Compiles `model` into a module whose `gage.policy` section holds `metadata`.
pub fn compile(model: &PolicyModel, metadata: &Metadata) -> Result<Vec<u8>, CompileError> {
    model.check()?;
    let packed: Vec<Vec<f32>> = model.layers.iter().map(mlp::pack).collect();
    let layout = Layout::new(model, &packed)?;

    let mut b = Builder::new();
    let math = math::Math::declare(&mut b, false);
    let forward = mlp::declare_forward(&mut b, model, &layout, &math);
    let rng = b.global(ValType::I64, &ConstExpr::i64_const(sampler::DEFAULT_SEED));
    let g = b.global(
        ValType::F32,
        &ConstExpr::f32_const(model.g.clamp(0.0, 1.0).into()),
    );
    let prng = sampler::Prng::declare(&mut b, rng, &math);
    sampler::declare_act(&mut b, model, &layout, &math, &prng, forward, g);
    sampler::declare_controls(&mut b, rng, g);
    let dims = [
        ("abi_version", abi::ABI_VERSION),
        ("obs_dim", model.obs_dim as i32),
        ("action_dim", model.action_dim as i32),
        ("obs_ptr", layout.obs as i32),
        ("action_ptr", layout.action as i32),
    ];
    for (name, value) in dims {
        let mut f = Function::new([]);
        f.instructions().i32_const(value).end();
        b.function(Some(name), &[], &[ValType::I32], &f);
    }

    let mut data = Vec::new();
    if let Some(n) = &model.normalization {
        let bytes: Vec<u8> = n
            .mean
            .iter()
            .chain(&n.denom)
            .flat_map(|v| v.to_le_bytes())
            .collect();
        data.push((layout.norm, bytes));
    }
    for (p, &at) in packed.iter().zip(&layout.layers) {
        data.push((at, p.iter().flat_map(|v| v.to_le_bytes()).collect()));
    }
    let json = serde_json::to_vec(metadata)?;
    let bytes = b.finish(layout.pages(), &data, &[(abi::METADATA_SECTION, json)]);
    validate(&bytes)?;
    Ok(bytes)
}

#[cfg(test)]
mod tests;
