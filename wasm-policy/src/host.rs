//! The sandbox: runs a policy module under wasmtime with a fuel budget per call and a
//! memory cap, after checking that it imports nothing and exports the ABI with the right
//! signatures. A module the host did not build is safe to run: the worst it can do is
//! be refused, trap, or run out of fuel, each reported as a [`HostError`].

use thiserror::Error;
use wasmtime::{
    Config, Engine, ExternType, Instance, Memory, Module, Store, StoreLimits, StoreLimitsBuilder,
    Trap, TypedFunc, ValType,
};

use crate::abi::{self, Metadata, Ty};

#[derive(Debug, Error)]
pub enum HostError {
    #[error("not a valid WebAssembly module: {0}")]
    Malformed(String),
    #[error("the module is {size} bytes, more than the cap of {cap}")]
    TooBig { size: usize, cap: usize },
    #[error("the module imports `{0}`; a policy module must import nothing")]
    Imports(String),
    #[error("the module does not export `{0}`")]
    MissingExport(String),
    #[error("export `{name}` is {found}; ABI version 1 needs {expected}")]
    WrongSignature {
        name: String,
        found: String,
        expected: String,
    },
    #[error("the module asks for {asked} bytes of memory, more than the cap of {cap}")]
    MemoryCap { asked: u64, cap: u64 },
    #[error("the module speaks ABI version {0}; this host speaks {v}", v = abi::ABI_VERSION)]
    AbiVersion(i32),
    #[error("the `gage.policy` section is not valid metadata: {0}")]
    Metadata(String),
    #[error("the module's {what} ({value}) do not fit its memory")]
    Layout { what: &'static str, value: i64 },
    #[error("expected {expected} observation values, got {got}")]
    ObservationSize { expected: usize, got: usize },
    #[error("the action buffer holds {got} values; the module gives {expected}")]
    ActionSize { expected: usize, got: usize },
    #[error("the call ran out of fuel ({0} units): the module loops or is too large")]
    OutOfFuel(u64),
    #[error("the module trapped: {0}")]
    Trap(String),
    #[error("act failed with code {code}: {reason}")]
    Act { code: i32, reason: &'static str },
    #[error("wasmtime: {0}")]
    Runtime(String),
}

fn runtime(e: impl std::fmt::Display) -> HostError {
    HostError::Runtime(e.to_string())
}

/// Limits of the sandbox.
#[derive(Clone, Debug)]
pub struct HostConfig {
    /// Fuel (about one unit per WebAssembly instruction) for each call into the module.
    pub fuel_per_call: u64,
    /// Largest linear memory a module may have.
    pub max_memory_bytes: u64,
    /// Largest module file accepted.
    pub max_module_bytes: usize,
}

impl Default for HostConfig {
    fn default() -> Self {
        Self {
            // A [512, 512] network takes about 0.4 M; 100 M stops a runaway loop in ~0.1 s.
            fuel_per_call: 100_000_000,
            max_memory_bytes: 64 << 20,
            max_module_bytes: 64 << 20,
        }
    }
}

/// The deterministic policy or GAGE sampling (the `act` mode of the ABI).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Deterministic,
    Stochastic,
}

impl Mode {
    fn code(self) -> i32 {
        match self {
            Mode::Deterministic => abi::MODE_DETERMINISTIC,
            Mode::Stochastic => abi::MODE_STOCHASTIC,
        }
    }
}

/// A wasmtime engine set up for policy modules. Cheap to share; one per process.
#[derive(Clone)]
pub struct Host {
    engine: Engine,
    cfg: HostConfig,
}

impl Host {
    pub fn new(cfg: HostConfig) -> Result<Self, HostError> {
        let mut config = Config::new();
        config.consume_fuel(true);
        let engine = Engine::new(&config).map_err(runtime)?;
        Ok(Self { engine, cfg })
    }

    /// Validates and compiles a module and checks it against the ABI.
    pub fn load(&self, bytes: &[u8]) -> Result<Policy, HostError> {
        if bytes.len() > self.cfg.max_module_bytes {
            return Err(HostError::TooBig {
                size: bytes.len(),
                cap: self.cfg.max_module_bytes,
            });
        }
        let module = Module::from_binary(&self.engine, bytes)
            .map_err(|e| HostError::Malformed(format!("{e:#}")))?;
        self.check_abi(&module)?;
        Ok(Policy {
            module,
            host: self.clone(),
            metadata: read_metadata(bytes)?,
        })
    }

    fn check_abi(&self, module: &Module) -> Result<(), HostError> {
        if let Some(import) = module.imports().next() {
            return Err(HostError::Imports(format!(
                "{}::{}",
                import.module(),
                import.name()
            )));
        }
        for export in abi::EXPORTS {
            let found = module
                .get_export(export.name)
                .ok_or_else(|| HostError::MissingExport(export.name.into()))?;
            let ok = match &found {
                ExternType::Func(f) => {
                    same(f.params(), export.params) && same(f.results(), export.results)
                }
                _ => false,
            };
            if !ok {
                return Err(HostError::WrongSignature {
                    name: export.name.into(),
                    found: describe(&found),
                    expected: format!("func {:?} -> {:?}", export.params, export.results),
                });
            }
        }
        match module.get_export(abi::MEMORY) {
            Some(ExternType::Memory(m)) => {
                let asked = m.minimum().saturating_mul(m.page_size());
                if asked > self.cfg.max_memory_bytes {
                    return Err(HostError::MemoryCap {
                        asked,
                        cap: self.cfg.max_memory_bytes,
                    });
                }
                Ok(())
            }
            Some(other) => Err(HostError::WrongSignature {
                name: abi::MEMORY.into(),
                found: describe(&other),
                expected: "a memory".into(),
            }),
            None => Err(HostError::MissingExport(abi::MEMORY.into())),
        }
    }
}

fn same(types: impl ExactSizeIterator<Item = ValType>, abi: &[Ty]) -> bool {
    types.len() == abi.len()
        && types.zip(abi).all(|(t, a)| {
            matches!(
                (t, a),
                (ValType::I32, Ty::I32) | (ValType::I64, Ty::I64) | (ValType::F32, Ty::F32)
            )
        })
}

fn describe(t: &ExternType) -> String {
    match t {
        ExternType::Func(f) => format!(
            "func {:?} -> {:?}",
            f.params().map(|p| p.to_string()).collect::<Vec<_>>(),
            f.results().map(|p| p.to_string()).collect::<Vec<_>>()
        ),
        ExternType::Memory(_) => "a memory".into(),
        ExternType::Global(_) => "a global".into(),
        ExternType::Table(_) => "a table".into(),
        ExternType::Tag(_) => "a tag".into(),
    }
}

/// The `gage.policy` section, if the module has one.
pub fn read_metadata(bytes: &[u8]) -> Result<Option<Metadata>, HostError> {
    for payload in wasmparser::Parser::new(0).parse_all(bytes) {
        let payload = payload.map_err(|e| HostError::Malformed(e.to_string()))?;
        if let wasmparser::Payload::CustomSection(c) = payload {
            if c.name() == abi::METADATA_SECTION {
                return serde_json::from_slice(c.data())
                    .map(Some)
                    .map_err(|e| HostError::Metadata(e.to_string()));
            }
        }
    }
    Ok(None)
}

/// A compiled, checked module. Instantiate it once per independent user of its state
/// (PRNG and goal achievement).
#[derive(Clone)]
pub struct Policy {
    module: Module,
    host: Host,
    pub metadata: Option<Metadata>,
}

struct Limits {
    limits: StoreLimits,
}

/// One instance of a policy with its own memory, PRNG and goal achievement.
pub struct Session {
    store: Store<Limits>,
    memory: Memory,
    act: TypedFunc<i32, i32>,
    seed: TypedFunc<i64, ()>,
    set_goal_achievement: TypedFunc<f32, ()>,
    obs_ptr: usize,
    action_ptr: usize,
    obs_dim: usize,
    action_dim: usize,
    fuel: u64,
    obs_bytes: Vec<u8>,
}

impl Policy {
    pub fn instantiate(&self) -> Result<Session, HostError> {
        let cfg = &self.host.cfg;
        let limits = StoreLimitsBuilder::new()
            .memory_size(cfg.max_memory_bytes as usize)
            .instances(1)
            .memories(1)
            // The ABI needs no table; a huge one would be memory outside the cap.
            .tables(1)
            .table_elements(0)
            .trap_on_grow_failure(true)
            .build();
        let mut store = Store::new(&self.host.engine, Limits { limits });
        store.limiter(|l| &mut l.limits);
        store.set_fuel(cfg.fuel_per_call).map_err(runtime)?;
        let instance =
            Instance::new(&mut store, &self.module, &[]).map_err(|e| trap(e, cfg.fuel_per_call))?;
        let memory = instance
            .get_memory(&mut store, abi::MEMORY)
            .ok_or_else(|| HostError::MissingExport(abi::MEMORY.into()))?;
        let mut s = Session {
            act: typed(&instance, &mut store, "act")?,
            seed: typed(&instance, &mut store, "seed")?,
            set_goal_achievement: typed(&instance, &mut store, "set_goal_achievement")?,
            store,
            memory,
            obs_ptr: 0,
            action_ptr: 0,
            obs_dim: 0,
            action_dim: 0,
            fuel: cfg.fuel_per_call,
            obs_bytes: Vec::new(),
        };
        let version = s.call_i32(&instance, "abi_version")?;
        if version != abi::ABI_VERSION {
            return Err(HostError::AbiVersion(version));
        }
        let size = s.memory.data_size(&s.store) as i64;
        let read = |what: &'static str, name: &str, s: &mut Session| -> Result<usize, HostError> {
            let v = s.call_i32(&instance, name)? as i64;
            if v < 0 || v > size {
                return Err(HostError::Layout { what, value: v });
            }
            Ok(v as usize)
        };
        s.obs_dim = read("observation count", "obs_dim", &mut s)?;
        s.action_dim = read("action count", "action_dim", &mut s)?;
        s.obs_ptr = read("observation pointer", "obs_ptr", &mut s)?;
        s.action_ptr = read("action pointer", "action_ptr", &mut s)?;
        for (what, at, n) in [
            ("observations", s.obs_ptr, s.obs_dim),
            ("actions", s.action_ptr, s.action_dim),
        ] {
            if (at + 4 * n) as i64 > size {
                return Err(HostError::Layout {
                    what,
                    value: at as i64,
                });
            }
        }
        s.obs_bytes = vec![0; 4 * s.obs_dim];
        Ok(s)
    }
}

fn typed<P: wasmtime::WasmParams, R: wasmtime::WasmResults>(
    instance: &Instance,
    store: &mut Store<Limits>,
    name: &str,
) -> Result<TypedFunc<P, R>, HostError> {
    instance
        .get_typed_func::<P, R>(&mut *store, name)
        .map_err(|_| HostError::MissingExport(name.into()))
}

/// A trap or error from a call, named.
fn trap(e: wasmtime::Error, fuel: u64) -> HostError {
    match e.downcast_ref::<Trap>() {
        Some(Trap::OutOfFuel) => HostError::OutOfFuel(fuel),
        Some(t) => HostError::Trap(t.to_string()),
        None => HostError::Trap(format!("{e:#}")),
    }
}

impl Session {
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn refuel(&mut self) -> Result<(), HostError> {
        self.store.set_fuel(self.fuel).map_err(runtime)
    }

    fn call_i32(&mut self, instance: &Instance, name: &str) -> Result<i32, HostError> {
        let f: TypedFunc<(), i32> = typed(instance, &mut self.store, name)?;
        self.refuel()?;
        f.call(&mut self.store, ()).map_err(|e| trap(e, self.fuel))
    }

    /// Restarts the module's PRNG: the same seed gives the same stochastic actions.
    pub fn seed(&mut self, seed: u64) -> Result<(), HostError> {
        self.refuel()?;
        self.seed
            .call(&mut self.store, seed as i64)
            .map_err(|e| trap(e, self.fuel))
    }

    /// Moves the flatness floor to the one goal achievement `g` gives (clamped to [0, 1]).
    pub fn set_goal_achievement(&mut self, g: f32) -> Result<(), HostError> {
        self.refuel()?;
        self.set_goal_achievement
            .call(&mut self.store, g)
            .map_err(|e| trap(e, self.fuel))
    }

    /// The action for one raw observation, in the task's units.
    pub fn act(&mut self, obs: &[f32], mode: Mode) -> Result<Vec<f32>, HostError> {
        let mut out = vec![0.0; self.action_dim];
        self.act_into(obs, mode, &mut out)?;
        Ok(out)
    }

    /// [`Session::act`] into a caller's buffer of `action_dim` values.
    pub fn act_into(&mut self, obs: &[f32], mode: Mode, out: &mut [f32]) -> Result<(), HostError> {
        if obs.len() != self.obs_dim {
            return Err(HostError::ObservationSize {
                expected: self.obs_dim,
                got: obs.len(),
            });
        }
        if out.len() != self.action_dim {
            return Err(HostError::ActionSize {
                expected: self.action_dim,
                got: out.len(),
            });
        }
        for (dst, v) in self.obs_bytes.chunks_exact_mut(4).zip(obs) {
            dst.copy_from_slice(&v.to_le_bytes());
        }
        self.memory
            .write(&mut self.store, self.obs_ptr, &self.obs_bytes)
            .map_err(runtime)?;
        self.refuel()?;
        let code = self
            .act
            .call(&mut self.store, mode.code())
            .map_err(|e| trap(e, self.fuel))?;
        if code != 0 {
            let reason = match code {
                abi::ERR_BAD_MODE => "unknown mode",
                abi::ERR_NON_FINITE_OBSERVATION => "an observation is NaN or infinite",
                _ => "unknown error",
            };
            return Err(HostError::Act { code, reason });
        }
        let data = self.memory.data(&self.store);
        let actions = &data[self.action_ptr..self.action_ptr + 4 * self.action_dim];
        for (o, b) in out.iter_mut().zip(actions.chunks_exact(4)) {
            *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        Ok(())
    }
}
