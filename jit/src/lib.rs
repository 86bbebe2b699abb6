//! feedlin-jit: a loaded plant's program blocks compiled to machine code with Cranelift at load time, the same operations in the
//! same order as feedlin-model's interpreter (the transcendental functions are the interpreter's own, libm's), so a block's
//! native results are bit for bit the interpreted ones; the guarded solves around the blocks stay in feedlin-model.

use cranelift_codegen::ir::{
    types, AbiParam, FuncRef, InstBuilder, MemFlagsData, Signature, StackSlotData, StackSlotKind,
    UserFuncName, Value,
};
use cranelift_codegen::settings::{self, Configurable};
use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext};
use cranelift_jit::{JITBuilder, JITModule};
use cranelift_module::{default_libcall_names, FuncId, Linkage, Module};
use feedlin_model::program::{Block, Body, NativeFn, NativeRoutine, Op, Program, NATIVE_ARGS};

/// The functions the generated code calls, by symbol: each the function the interpreter calls for that op.
mod shims {
    pub extern "C" fn pow(x: f64, y: f64) -> f64 {
        libm::pow(x, y)
    }
    macro_rules! unary {
        ($($f:ident)*) => {$(
            pub extern "C" fn $f(x: f64) -> f64 {
                libm::$f(x)
            }
        )*};
    }
    unary!(sin cos tan exp log atan sinh cosh tanh);
    /// sin(x) then cos(x) into `out[0..2]` (a pointer, not a pair of return registers: Cranelift's multi-value returns need
    /// not match the C ABI's struct return on every target).
    ///
    /// # Safety
    /// `out` points to two writable f64.
    pub unsafe extern "C" fn sincos(x: f64, out: *mut f64) {
        let (s, c) = libm::sincos(x);
        unsafe {
            *out = s;
            *out.add(1) = c;
        }
    }
}

/// The unary transcendental ops, by symbol.
const UNARY: [(Op, &str, extern "C" fn(f64) -> f64); 9] = [
    (Op::Sin, "feedlin_sin", shims::sin),
    (Op::Cos, "feedlin_cos", shims::cos),
    (Op::Tan, "feedlin_tan", shims::tan),
    (Op::Exp, "feedlin_exp", shims::exp),
    (Op::Log, "feedlin_log", shims::log),
    (Op::Atan, "feedlin_atan", shims::atan),
    (Op::Sinh, "feedlin_sinh", shims::sinh),
    (Op::Cosh, "feedlin_cosh", shims::cosh),
    (Op::Tanh, "feedlin_tanh", shims::tanh),
];

/// A program's native code: the table to give [`Program::with_native`], and the module that owns the code (which must outlive
/// every call through the table).
pub struct Compiled {
    pub native: Vec<NativeRoutine>,
    /// Blocks compiled, and blocks left to the interpreter (Cranelift refused them).
    pub blocks: usize,
    pub refused: usize,
    _module: JITModule,
}

/// Compiles every block of `program` for the host. Err when the host has no Cranelift backend; a block Cranelift refuses is
/// left to the interpreter (counted in [`Compiled::refused`]).
pub fn compile(program: &Program<'_>) -> Result<Compiled, String> {
    let mut module = host_module()?;
    let ptr = module.target_config().pointer_type();
    let imports = Imports::declare(&mut module, ptr)?;
    let mut block_sig = module.make_signature();
    block_sig.params.push(AbiParam::new(ptr));
    block_sig.params.push(AbiParam::new(ptr));
    let mut cx = BlockCx {
        module,
        imports,
        sig: block_sig,
        ctx: None,
        fctx: FunctionBuilderContext::new(),
    };
    let (mut blocks, mut refused) = (0, 0);
    // Per routine, the ids of its (body, factors) functions.
    let mut ids: Vec<[Option<FuncId>; 2]> = vec![];
    for r in program.all_routines() {
        let pair = match &r.body {
            Body::Eval(b) => [Some(b), None],
            Body::Solve {
                b_beta, factors, ..
            } => [Some(b_beta), factors.as_ref().map(|f| &f.block)],
        };
        let mut out = [None, None];
        for (slot, block) in out.iter_mut().zip(pair) {
            let Some(block) = block else { continue };
            match cx.define(block)? {
                Some(id) => {
                    *slot = Some(id);
                    blocks += 1;
                }
                None => refused += 1,
            }
        }
        ids.push(out);
    }
    let mut module = cx.module;
    module.finalize_definitions().map_err(|e| e.to_string())?;
    let native = native_table(&module, &ids);
    Ok(Compiled {
        native,
        blocks,
        refused,
        _module: module,
    })
}

/// A JIT module for the host, with the shims' symbols.
fn host_module() -> Result<JITModule, String> {
    let mut flags = settings::builder();
    // Calls to the shims go through 64-bit absolute addresses: the JIT's code may lie far from this binary's.
    for (k, v) in [
        ("use_colocated_libcalls", "false"),
        ("is_pic", "false"),
        ("opt_level", "speed"),
    ] {
        flags.set(k, v).map_err(|e| e.to_string())?;
    }
    let isa = cranelift_native::builder()
        .map_err(|e| format!("host not supported by Cranelift: {e}"))?
        .finish(settings::Flags::new(flags))
        .map_err(|e| e.to_string())?;
    let mut jb = JITBuilder::with_isa(isa, default_libcall_names());
    jb.symbol("feedlin_pow", shims::pow as *const u8);
    jb.symbol("feedlin_sincos", shims::sincos as *const u8);
    for (_, name, f) in UNARY {
        jb.symbol(name, f as *const u8);
    }
    Ok(JITModule::new(jb))
}

/// What defining one block's function needs: the module, the shims, the `(args, regs)` signature and reusable contexts.
struct BlockCx {
    module: JITModule,
    imports: Imports,
    sig: Signature,
    ctx: Option<cranelift_codegen::Context>,
    fctx: FunctionBuilderContext,
}

impl BlockCx {
    /// Defines `block`'s function: its id, or None where Cranelift refuses it (the interpreter runs that block).
    fn define(&mut self, block: &Block<'_>) -> Result<Option<FuncId>, String> {
        let ptr = self.module.target_config().pointer_type();
        let id = self
            .module
            .declare_anonymous_function(&self.sig)
            .map_err(|e| e.to_string())?;
        let mut ctx = self
            .ctx
            .take()
            .unwrap_or_else(|| self.module.make_context());
        ctx.func.signature = self.sig.clone();
        ctx.func.name = UserFuncName::user(0, id.as_u32());
        let built = {
            let mut fb = FunctionBuilder::new(&mut ctx.func, &mut self.fctx);
            let refs = self.imports.refs(&mut self.module, &mut fb);
            let built = emit(&mut fb, block, &refs, ptr);
            if built.is_err() {
                // A well-formed function to finalize (and then drop): emit stops before its own return.
                fb.ins().return_(&[]);
            }
            fb.finalize(self.module.target_config());
            built
        };
        let defined = built.and_then(|()| {
            self.module
                .define_function(id, &mut ctx)
                .map_err(|e| e.to_string())
        });
        self.module.clear_context(&mut ctx);
        self.ctx = Some(ctx);
        Ok(defined.ok().map(|()| id))
    }
}

/// The finalized functions as [`Program::with_native`]'s table.
fn native_table(module: &JITModule, ids: &[[Option<FuncId>; 2]]) -> Vec<NativeRoutine> {
    let f = |id: Option<FuncId>| {
        id.map(|id| {
            let p = module.get_finalized_function(id);
            // SAFETY: the function was defined with the block signature (two pointers, no result) in the host's default
            // calling convention, which is `extern "C"`.
            unsafe { std::mem::transmute::<*const u8, NativeFn>(p) }
        })
    };
    ids.iter()
        .map(|pair| NativeRoutine {
            body: f(pair[0]),
            factors: f(pair[1]),
        })
        .collect()
}

/// The shims, declared in the module.
struct Imports {
    unary: Vec<(Op, FuncId)>,
    pow: FuncId,
    sincos: FuncId,
}

/// The shims, referenced from the function being built.
struct Refs {
    unary: Vec<(Op, FuncRef)>,
    pow: FuncRef,
    sincos: FuncRef,
}

impl Imports {
    /// Declares the shims in `module`.
    fn declare(module: &mut JITModule, ptr: types::Type) -> Result<Imports, String> {
        let f64sig = |params: &[types::Type], module: &JITModule| {
            let mut s = module.make_signature();
            s.params.extend(params.iter().map(|&t| AbiParam::new(t)));
            s.returns.push(AbiParam::new(types::F64));
            s
        };
        let import = |module: &mut JITModule, name: &str, sig: &Signature| {
            module
                .declare_function(name, Linkage::Import, sig)
                .map_err(|e| e.to_string())
        };
        let unary_sig = f64sig(&[types::F64], module);
        let pow_sig = f64sig(&[types::F64, types::F64], module);
        let mut sincos_sig = module.make_signature();
        sincos_sig.params.push(AbiParam::new(types::F64));
        sincos_sig.params.push(AbiParam::new(ptr));
        let mut unary = Vec::new();
        for (op, name, _) in UNARY {
            unary.push((op, import(module, name, &unary_sig)?));
        }
        Ok(Imports {
            unary,
            pow: import(module, "feedlin_pow", &pow_sig)?,
            sincos: import(module, "feedlin_sincos", &sincos_sig)?,
        })
    }

    fn refs(&self, module: &mut JITModule, fb: &mut FunctionBuilder<'_>) -> Refs {
        Refs {
            unary: self
                .unary
                .iter()
                .map(|&(op, id)| (op, module.declare_func_in_func(id, fb.func)))
                .collect(),
            pow: module.declare_func_in_func(self.pow, fb.func),
            sincos: module.declare_func_in_func(self.sincos, fb.func),
        }
    }
}

/// The block's code as one Cranelift function `(args, regs)`: registers are SSA values (constants as immediates, loads from
/// the argument slices), each instruction the interpreter's expression in its order, and only the results stored to `regs`.
/// Err for a block that reads a register before anything wrote it (the interpreter would read a stale one; no generated
/// block does).
fn emit(
    fb: &mut FunctionBuilder<'_>,
    b: &Block<'_>,
    refs: &Refs,
    ptr: types::Type,
) -> Result<(), String> {
    let entry = fb.create_block();
    fb.append_block_params_for_function_params(entry);
    fb.switch_to_block(entry);
    fb.seal_block(entry);
    let (args, regs) = (fb.block_params(entry)[0], fb.block_params(entry)[1]);
    let mut v = Registers(vec![None; b.registers as usize]);
    for (r, &c) in b.consts.iter().enumerate() {
        let x = fb.ins().f64const(c);
        v.set(r as u32, x)?;
    }
    load_arguments(fb, b, args, ptr, &mut v)?;
    let sincos_slot =
        fb.create_sized_stack_slot(StackSlotData::new(StackSlotKind::ExplicitSlot, 16, 3));
    let mut d = b.first;
    let mut code = b.code.iter();
    for run in b.runs {
        for _ in 0..run.len {
            let i = code.next().ok_or("runs longer than the code")?;
            if run.op == Op::SinCos {
                let p = fb.ins().stack_addr(ptr, sincos_slot, 0);
                let a = v.get(i.a)?;
                fb.ins().call(refs.sincos, &[a, p]);
                let s = fb.ins().stack_load(ptr, types::F64, sincos_slot, 0);
                let c = fb.ins().stack_load(ptr, types::F64, sincos_slot, 8);
                v.set(d, s)?;
                v.set(d + 1, c)?;
                d += 2;
            } else {
                let operands = [v.get(i.a), v.get(i.b), v.get(i.c), v.get(i.d)];
                let r = op_value(fb, run.op, operands, refs)?;
                v.set(d, r)?;
                d += 1;
            }
        }
    }
    if code.next().is_some() {
        return Err("code longer than its runs".into());
    }
    let reg_mem = MemFlagsData::trusted();
    for &o in b.outs {
        let x = v.get(o)?;
        let off = i32::try_from(o as u64 * 8).map_err(|_| "register offset too large")?;
        fb.ins().store(reg_mem, x, regs, off);
    }
    fb.ins().return_(&[]);
    Ok(())
}

/// The block's registers as SSA values (None until written).
struct Registers(Vec<Option<Value>>);

impl Registers {
    fn set(&mut self, r: u32, x: Value) -> Result<(), String> {
        *self.0.get_mut(r as usize).ok_or("register out of range")? = Some(x);
        Ok(())
    }

    fn get(&self, r: u32) -> Result<Value, String> {
        self.0
            .get(r as usize)
            .copied()
            .flatten()
            .ok_or_else(|| format!("register {r} read before it is written"))
    }
}

/// The block's loads: each argument's base pointer read once from the pointer table, then each entry.
fn load_arguments(
    fb: &mut FunctionBuilder<'_>,
    b: &Block<'_>,
    args: Value,
    ptr: types::Type,
    v: &mut Registers,
) -> Result<(), String> {
    // Argument slices are only read, never alias the register file, and are f64-aligned.
    let arg_mem = MemFlagsData::trusted().with_readonly();
    let mut bases = [None; NATIVE_ARGS.len()];
    for l in b.loads {
        let k = NATIVE_ARGS
            .iter()
            .position(|&a| a == l.arg)
            .ok_or("a load from an argument a block cannot read")?;
        let base = match bases[k] {
            Some(p) => p,
            None => {
                let p = fb
                    .ins()
                    .load(ptr, arg_mem, args, (k * ptr.bytes() as usize) as i32);
                bases[k] = Some(p);
                p
            }
        };
        let off = i32::try_from(l.index as u64 * 8).map_err(|_| "load offset too large")?;
        let x = fb.ins().load(types::F64, arg_mem, base, off);
        v.set(l.reg, x)?;
    }
    Ok(())
}

/// The value of one single-result instruction of `op` over its operand registers' values (a, b, c, d; an op reads only those it
/// names, so an unwritten operand it ignores is no error), in the interpreter's order of operations.
fn op_value(
    fb: &mut FunctionBuilder<'_>,
    op: Op,
    [a, b, c, d]: [Result<Value, String>; 4],
    refs: &Refs,
) -> Result<Value, String> {
    let call1 = |fb: &mut FunctionBuilder<'_>, f: FuncRef, args: &[Value]| {
        let c = fb.ins().call(f, args);
        fb.inst_results(c)[0]
    };
    let (x, y, z, w) = (|| a.clone(), || b.clone(), || c.clone(), || d.clone());
    Ok(match op {
        Op::Add => fb.ins().fadd(x()?, y()?),
        Op::Sub => fb.ins().fsub(x()?, y()?),
        Op::Mul => fb.ins().fmul(x()?, y()?),
        Op::Div => fb.ins().fdiv(x()?, y()?),
        Op::Neg => fb.ins().fneg(x()?),
        Op::MulAdd => {
            let p = fb.ins().fmul(x()?, y()?);
            fb.ins().fadd(p, z()?)
        }
        Op::MulSub => {
            let p = fb.ins().fmul(x()?, y()?);
            fb.ins().fsub(z()?, p)
        }
        Op::MulRSub => {
            let p = fb.ins().fmul(x()?, y()?);
            fb.ins().fsub(p, z()?)
        }
        Op::Mul3 => {
            let p = fb.ins().fmul(x()?, y()?);
            fb.ins().fmul(p, z()?)
        }
        Op::NegMul => {
            let p = fb.ins().fmul(x()?, y()?);
            fb.ins().fneg(p)
        }
        Op::Dot => {
            let p = fb.ins().fmul(x()?, y()?);
            let q = fb.ins().fmul(z()?, w()?);
            fb.ins().fadd(p, q)
        }
        Op::DotSub => {
            let p = fb.ins().fmul(x()?, y()?);
            let q = fb.ins().fmul(z()?, w()?);
            fb.ins().fsub(p, q)
        }
        // IEEE square root is correctly rounded, so the instruction gives libm::sqrt's bits.
        Op::Sqrt => fb.ins().sqrt(x()?),
        Op::Pow => call1(fb, refs.pow, &[x()?, y()?]),
        Op::SinCos => unreachable!("two results: emitted by the caller"),
        op => {
            let f = refs
                .unary
                .iter()
                .find(|(o, _)| *o == op)
                .map(|&(_, f)| f)
                .ok_or_else(|| format!("no native code for {op:?}"))?;
            call1(fb, f, &[x()?])
        }
    })
}
