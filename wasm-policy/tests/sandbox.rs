//! Hostile modules are refused or trapped, and the same host goes on running good ones.

use wasm_encoder::{
    BlockType, CodeSection, EntityType, ExportKind, ExportSection, Function, FunctionSection,
    ImportSection, MemorySection, MemoryType, Module, RefType, TableSection, TableType,
    TypeSection, ValType,
};
use wasm_policy::abi::{self, Metadata, Ty};
use wasm_policy::{
    compile, Activation, Dense, Head, Host, HostConfig, HostError, Mode, PolicyModel,
};

/// How a hand-made module departs from a well-behaved one.
#[derive(Default)]
struct Hostile {
    import: bool,
    /// (minimum, maximum) pages
    memory: Option<(u64, Option<u64>)>,
    /// `act` with this body instead of `i32.const 0`
    act: Option<fn(&mut Function)>,
    /// `act` takes an f32 instead of an i32
    wrong_act_signature: bool,
    /// a funcref table of this many elements
    table: Option<u64>,
}

fn val(t: Ty) -> ValType {
    match t {
        Ty::I32 => ValType::I32,
        Ty::I64 => ValType::I64,
        Ty::F32 => ValType::F32,
    }
}

/// A module exporting the ABI (all functions return 0 or 1), modified by `h`.
fn module(h: &Hostile) -> Vec<u8> {
    let mut types = TypeSection::new();
    let mut imports = ImportSection::new();
    let mut functions = FunctionSection::new();
    let mut code = CodeSection::new();
    let mut exports = ExportSection::new();
    let offset = if h.import {
        types.ty().function([], []);
        imports.import("env", "spy", EntityType::Function(0));
        1
    } else {
        0
    };
    for (i, e) in abi::EXPORTS.iter().enumerate() {
        let mut params: Vec<ValType> = e.params.iter().map(|&t| val(t)).collect();
        if e.name == "act" && h.wrong_act_signature {
            params = vec![ValType::F32];
        }
        types
            .ty()
            .function(params, e.results.iter().map(|&t| val(t)));
        let index = offset + i as u32;
        functions.function(index);
        let mut f = Function::new([]);
        match (e.name, h.act) {
            ("act", Some(body)) => body(&mut f),
            _ => {
                if !e.results.is_empty() {
                    f.instructions()
                        .i32_const(i32::from(e.name == "abi_version"));
                }
                f.instructions().end();
            }
        }
        code.function(&f);
        exports.export(e.name, ExportKind::Func, index);
    }
    let (min, max) = h.memory.unwrap_or((1, Some(1)));
    let mut memories = MemorySection::new();
    memories.memory(MemoryType {
        minimum: min,
        maximum: max,
        memory64: false,
        shared: false,
        page_size_log2: None,
    });
    exports.export("memory", ExportKind::Memory, 0);
    let mut tables = TableSection::new();
    if let Some(n) = h.table {
        tables.table(TableType {
            element_type: RefType::FUNCREF,
            table64: false,
            minimum: n,
            maximum: None,
            shared: false,
        });
    }
    let mut m = Module::new();
    m.section(&types);
    if h.import {
        m.section(&imports);
    }
    m.section(&functions)
        .section(&tables)
        .section(&memories)
        .section(&exports)
        .section(&code);
    m.finish()
}

fn good_policy() -> (PolicyModel, Vec<u8>) {
    let m = PolicyModel {
        obs_dim: 2,
        action_dim: 1,
        normalization: None,
        layers: vec![Dense {
            inputs: 2,
            outputs: 1,
            weight: vec![0.5, -0.25],
            bias: vec![0.125],
        }],
        activation: Activation::Relu,
        head: Head::Gaussian {
            sigma: vec![0.1],
            sigma0: 0.5,
        },
        action_bounds: vec![(-2.0, 2.0)],
        g: 0.0,
    };
    let meta = Metadata::bare("test", "ppo", 0.0);
    let bytes = compile(&m, &meta).unwrap();
    (m, bytes)
}

/// The host still runs a good module correctly.
fn still_serves(host: &Host) {
    let (_, bytes) = good_policy();
    let mut s = host.load(&bytes).unwrap().instantiate().unwrap();
    // mean = 0.5 * 1 - 0.25 * 2 + 0.125 = 0.125 -> task units 0.25
    assert_eq!(s.act(&[1.0, 2.0], Mode::Deterministic).unwrap(), vec![0.25]);
}

fn small_host() -> Host {
    Host::new(HostConfig {
        fuel_per_call: 1_000_000,
        max_memory_bytes: 4 << 20,
        max_module_bytes: 1 << 20,
    })
    .unwrap()
}

/// Loads, instantiates and runs the module made from `h` in a small sandbox; asserts the
/// error is the one `expected` accepts, then that the same host still serves.
fn assert_stopped(h: Hostile, expected: fn(&HostError) -> bool) {
    let host = small_host();
    let run = || -> Result<Vec<f32>, HostError> {
        host.load(&module(&h))?
            .instantiate()?
            .act(&[], Mode::Deterministic)
    };
    let err = run().expect_err("the sandbox stops the module");
    assert!(expected(&err), "unexpected error: {err}");
    still_serves(&host);
}

#[test]
fn an_infinite_loop_runs_out_of_fuel() {
    assert_stopped(
        Hostile {
            act: Some(|f| {
                f.instructions()
                    .loop_(BlockType::Empty)
                    .br(0)
                    .end()
                    .i32_const(0)
                    .end();
            }),
            ..Default::default()
        },
        |e| matches!(e, HostError::OutOfFuel(_)),
    );
}

#[test]
fn growing_memory_past_the_cap_traps() {
    assert_stopped(
        Hostile {
            memory: Some((1, None)),
            act: Some(|f| {
                f.instructions()
                    .loop_(BlockType::Empty)
                    .i32_const(1)
                    .memory_grow(0)
                    .drop()
                    .br(0)
                    .end()
                    .i32_const(0)
                    .end();
            }),
            ..Default::default()
        },
        |e| matches!(e, HostError::Trap(_)),
    );
}

#[test]
fn a_memory_larger_than_the_cap_is_refused() {
    assert_stopped(
        Hostile {
            memory: Some((1000, Some(1000))),
            ..Default::default()
        },
        |e| matches!(e, HostError::MemoryCap { .. }),
    );
}

#[test]
fn a_huge_table_is_refused() {
    // The ABI needs no table; a large one would be memory outside the cap.
    assert_stopped(
        Hostile {
            table: Some(1 << 30),
            ..Default::default()
        },
        |e| matches!(e, HostError::Trap(_)),
    );
}

#[test]
fn unbounded_recursion_traps() {
    assert_stopped(
        Hostile {
            // act is function 7 (the ABI's order): it calls itself
            act: Some(|f| {
                f.instructions().i32_const(0).call(7).end();
            }),
            ..Default::default()
        },
        |e| matches!(e, HostError::Trap(_) | HostError::OutOfFuel(_)),
    );
}

#[test]
fn an_import_is_refused() {
    assert_stopped(
        Hostile {
            import: true,
            ..Default::default()
        },
        |e| matches!(e, HostError::Imports(what) if what == "env::spy"),
    );
}

#[test]
fn a_wrong_export_signature_is_refused() {
    assert_stopped(
        Hostile {
            wrong_act_signature: true,
            ..Default::default()
        },
        |e| matches!(e, HostError::WrongSignature { name, .. } if name == "act"),
    );
}

#[test]
fn truncated_and_garbage_files_are_refused() {
    let host = small_host();
    let (_, bytes) = good_policy();
    for bad in [
        &bytes[..bytes.len() / 2],
        &bytes[..7],
        b"not wasm at all".as_slice(),
        &[],
    ] {
        let err = host.load(bad).err().expect("refused");
        assert!(matches!(err, HostError::Malformed(_)), "{err}");
    }
    still_serves(&host);
}

#[test]
fn a_module_without_the_abi_is_refused() {
    let host = small_host();
    let err = host
        .load(&wasm_policy::codegen::math::test_module())
        .err()
        .unwrap();
    assert!(matches!(err, HostError::MissingExport(_)), "{err}");
    still_serves(&host);
}
