//! Scalar expressions in `t` (seconds) and `i` (1-based vehicle index).
//!
//! Text is parsed by `evalexpr` and then compiled into a small tree of our own, so that
//! evaluation costs nanoseconds rather than a hash-map lookup per variable, and so that
//! the vehicle index can be folded in as a constant per vehicle.
//!
//! Supported: numbers, `t`, `i`, `pi`, `+ - * / % ^`, comparisons, `&& || !`,
//! `if(cond, a, b)`, `step(x)` (1 for x ≥ 0, else 0), `min`, `max`, `exp`, `ln`, `sqrt`,
//! `abs`, `sin`, `cos`, `tan`, `atan`, `tanh`, `floor`, `ceil`. Booleans are 1 and 0.

use evalexpr::{DefaultNumericTypes, Node, Operator, Value};
use thiserror::Error;

/// Why an expression could not be compiled.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("cannot read expression `{text}`: {reason}")]
pub struct ExprError {
    pub text: String,
    pub reason: String,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Func1 {
    Exp,
    Ln,
    Sqrt,
    Abs,
    Sin,
    Cos,
    Tan,
    Atan,
    Tanh,
    Floor,
    Ceil,
    Step,
    Not,
    Neg,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Func2 {
    Add,
    Sub,
    Mul,
    Div,
    Rem,
    Pow,
    Min,
    Max,
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
    And,
    Or,
}

#[derive(Debug, Clone, PartialEq)]
enum Tree {
    Const(f64),
    T,
    I,
    Unary(Func1, Box<Tree>),
    Binary(Func2, Box<Tree>, Box<Tree>),
    If(Box<Tree>, Box<Tree>, Box<Tree>),
}

/// A stack-machine instruction; `if` compiles to jumps so only one branch runs.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
    Const(f64),
    T,
    I,
    Unary(Func1),
    Binary(Func2),
    /// Pops; jumps to the target when the value is 0 (false).
    JumpIfFalse(usize),
    Jump(usize),
}

/// The tree flattened for evaluation: a tree walk costs a pointer chase and a call per
/// node, which for the paper's profiles cost more than their `exp` and `cos`.
#[derive(Debug, Clone, PartialEq)]
struct Program {
    ops: Vec<Op>,
}

/// Deepest evaluation stack a program may need.
const MAX_STACK: usize = 32;

impl Program {
    fn compile(tree: &Tree) -> Result<Self, String> {
        let mut ops = Vec::new();
        emit(tree, &mut ops);
        // Depth check: simulate the stack.
        let (mut depth, mut max) = (0usize, 0usize);
        for op in &ops {
            match op {
                Op::Const(_) | Op::T | Op::I => depth += 1,
                Op::Unary(_) | Op::Jump(_) => {}
                Op::Binary(_) | Op::JumpIfFalse(_) => depth -= 1,
            }
            max = max.max(depth);
        }
        if max > MAX_STACK {
            return Err(format!("the expression nests deeper than {MAX_STACK} levels"));
        }
        Ok(Self { ops })
    }

    #[inline]
    fn eval(&self, t: f64, i: f64) -> f64 {
        let mut stack = [0.0f64; MAX_STACK];
        let mut sp = 0usize;
        let mut pc = 0usize;
        let ops = &self.ops[..];
        while let Some(op) = ops.get(pc) {
            pc += 1;
            match *op {
                Op::Const(c) => {
                    stack[sp] = c;
                    sp += 1;
                }
                Op::T => {
                    stack[sp] = t;
                    sp += 1;
                }
                Op::I => {
                    stack[sp] = i;
                    sp += 1;
                }
                Op::Unary(f) => stack[sp - 1] = f.apply(stack[sp - 1]),
                Op::Binary(f) => {
                    sp -= 1;
                    stack[sp - 1] = f.apply(stack[sp - 1], stack[sp]);
                }
                Op::JumpIfFalse(target) => {
                    sp -= 1;
                    if !truth(stack[sp]) {
                        pc = target;
                    }
                }
                Op::Jump(target) => pc = target,
            }
        }
        stack[0]
    }
}

fn emit(tree: &Tree, ops: &mut Vec<Op>) {
    match tree {
        Tree::Const(c) => ops.push(Op::Const(*c)),
        Tree::T => ops.push(Op::T),
        Tree::I => ops.push(Op::I),
        Tree::Unary(f, x) => {
            emit(x, ops);
            ops.push(Op::Unary(*f));
        }
        Tree::Binary(f, a, b) => {
            emit(a, ops);
            emit(b, ops);
            ops.push(Op::Binary(*f));
        }
        Tree::If(c, a, b) => {
            emit(c, ops);
            let jump_else = ops.len();
            ops.push(Op::JumpIfFalse(0));
            emit(a, ops);
            let jump_end = ops.len();
            ops.push(Op::Jump(0));
            let else_at = ops.len();
            emit(b, ops);
            let end = ops.len();
            ops[jump_else] = Op::JumpIfFalse(else_at);
            ops[jump_end] = Op::Jump(end);
        }
    }
}

/// Reusable lane buffers for [`Expr::eval_lanes`], so that steady-state evaluation does
/// not allocate.
#[derive(Debug, Default, Clone)]
pub struct LanePool {
    free: Vec<Vec<f64>>,
}

impl LanePool {
    fn take(&mut self, lanes: usize) -> Vec<f64> {
        let mut v = self.free.pop().unwrap_or_default();
        v.clear();
        v.resize(lanes, 0.0);
        v
    }

    fn give(&mut self, v: Vec<f64>) {
        self.free.push(v);
    }
}

/// A value during lane evaluation: the same for every vehicle, or one per vehicle.
enum LaneVal {
    Uniform(f64),
    Lanes(Vec<f64>),
}

/// Evaluation context for [`Tree::eval_lanes`].
struct LaneCtx<'a> {
    t: f64,
    lanes_i: &'a [f64],
    pool: &'a mut LanePool,
    /// A hash of every discontinuous outcome (branch taken, comparison, step, floor…): two
    /// instants with the same key lie on the same smooth piece of the expression.
    key: u64,
}

impl LaneCtx<'_> {
    fn mix(&mut self, v: &LaneVal) {
        let mut mix1 = |x: f64| self.key = (self.key ^ x.to_bits()).wrapping_mul(0x0100_0000_01b3);
        match v {
            LaneVal::Uniform(x) => mix1(*x),
            LaneVal::Lanes(l) => l.iter().for_each(|x| mix1(*x)),
        }
    }
}

impl Func1 {
    /// Whether the output jumps somewhere (so interpolating across it would be wrong).
    fn is_discontinuous(self) -> bool {
        matches!(self, Func1::Step | Func1::Not | Func1::Floor | Func1::Ceil)
    }
}

impl Func2 {
    fn is_discontinuous(self) -> bool {
        !matches!(
            self,
            Func2::Add | Func2::Sub | Func2::Mul | Func2::Div | Func2::Pow | Func2::Min | Func2::Max
        )
    }
}

impl Tree {
    /// Evaluates for many vehicles at once. Sub-expressions that do not involve `i` are
    /// computed once (so `cos(0.1*t)` costs one call per tick for the whole fleet), and an
    /// `if` whose condition involves only `t` runs one branch.
    fn eval_lanes(&self, cx: &mut LaneCtx<'_>) -> LaneVal {
        let out = match self {
            Tree::Const(c) => LaneVal::Uniform(*c),
            Tree::T => LaneVal::Uniform(cx.t),
            Tree::I => {
                let mut v = cx.pool.take(cx.lanes_i.len());
                v.copy_from_slice(cx.lanes_i);
                LaneVal::Lanes(v)
            }
            Tree::Unary(f, x) => {
                let out = match x.eval_lanes(cx) {
                    LaneVal::Uniform(a) => LaneVal::Uniform(f.apply(a)),
                    LaneVal::Lanes(mut v) => {
                        v.iter_mut().for_each(|a| *a = f.apply(*a));
                        LaneVal::Lanes(v)
                    }
                };
                if f.is_discontinuous() {
                    cx.mix(&out);
                }
                out
            }
            Tree::Binary(f, a, b) => {
                let out = match (a.eval_lanes(cx), b.eval_lanes(cx)) {
                    (LaneVal::Uniform(x), LaneVal::Uniform(y)) => LaneVal::Uniform(f.apply(x, y)),
                    (LaneVal::Uniform(x), LaneVal::Lanes(mut v)) => {
                        v.iter_mut().for_each(|y| *y = f.apply(x, *y));
                        LaneVal::Lanes(v)
                    }
                    (LaneVal::Lanes(mut v), LaneVal::Uniform(y)) => {
                        v.iter_mut().for_each(|x| *x = f.apply(*x, y));
                        LaneVal::Lanes(v)
                    }
                    (LaneVal::Lanes(mut v), LaneVal::Lanes(w)) => {
                        v.iter_mut().zip(&w).for_each(|(x, y)| *x = f.apply(*x, *y));
                        cx.pool.give(w);
                        LaneVal::Lanes(v)
                    }
                };
                // Comparisons and logic jump between 0 and 1. For `%` the output itself is
                // mixed, so every sample differs and such a profile is always evaluated
                // exactly rather than interpolated across a wrap.
                if f.is_discontinuous() {
                    cx.mix(&out);
                }
                out
            }
            Tree::If(c, a, b) => {
                let cond = c.eval_lanes(cx);
                match &cond {
                    LaneVal::Uniform(c) => cx.mix(&LaneVal::Uniform(bool_f(truth(*c)))),
                    LaneVal::Lanes(l) => {
                        for c in l {
                            cx.mix(&LaneVal::Uniform(bool_f(truth(*c))));
                        }
                    }
                }
                match cond {
                    LaneVal::Uniform(c) if truth(c) => a.eval_lanes(cx),
                    LaneVal::Uniform(_) => b.eval_lanes(cx),
                    LaneVal::Lanes(mut cond) => {
                        let (x, y) = (a.eval_lanes(cx), b.eval_lanes(cx));
                        for (k, c) in cond.iter_mut().enumerate() {
                            let pick = |v: &LaneVal| match v {
                                LaneVal::Uniform(u) => *u,
                                LaneVal::Lanes(l) => l[k],
                            };
                            *c = if truth(*c) { pick(&x) } else { pick(&y) };
                        }
                        for v in [x, y] {
                            if let LaneVal::Lanes(l) = v {
                                cx.pool.give(l);
                            }
                        }
                        LaneVal::Lanes(cond)
                    }
                }
            }
        };
        out
    }

    /// Folds constant sub-trees (without binding `i`).
    fn fold(&self) -> Tree {
        match self {
            Tree::Const(_) | Tree::T | Tree::I => self.clone(),
            Tree::Unary(f, x) => match x.fold() {
                Tree::Const(c) => Tree::Const(f.apply(c)),
                x => Tree::Unary(*f, Box::new(x)),
            },
            Tree::Binary(f, a, b) => match (a.fold(), b.fold()) {
                (Tree::Const(a), Tree::Const(b)) => Tree::Const(f.apply(a, b)),
                (a, b) => Tree::Binary(*f, Box::new(a), Box::new(b)),
            },
            Tree::If(c, a, b) => match c.fold() {
                Tree::Const(c) if truth(c) => a.fold(),
                Tree::Const(_) => b.fold(),
                c => Tree::If(Box::new(c), Box::new(a.fold()), Box::new(b.fold())),
            },
        }
    }
}

/// A compiled scalar expression f(t, i).
#[derive(Debug, Clone, PartialEq)]
pub struct Expr {
    text: String,
    tree: Tree,
    program: Program,
}

fn truth(x: f64) -> bool {
    x != 0.0
}

fn bool_f(b: bool) -> f64 {
    if b {
        1.0
    } else {
        0.0
    }
}

impl Func1 {
    fn apply(self, x: f64) -> f64 {
        match self {
            Func1::Exp => x.exp(),
            Func1::Ln => x.ln(),
            Func1::Sqrt => x.sqrt(),
            Func1::Abs => x.abs(),
            Func1::Sin => x.sin(),
            Func1::Cos => x.cos(),
            Func1::Tan => x.tan(),
            Func1::Atan => x.atan(),
            Func1::Tanh => x.tanh(),
            Func1::Floor => x.floor(),
            Func1::Ceil => x.ceil(),
            Func1::Step => bool_f(x >= 0.0),
            Func1::Not => bool_f(!truth(x)),
            Func1::Neg => -x,
        }
    }
}

impl Func2 {
    fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            Func2::Add => a + b,
            Func2::Sub => a - b,
            Func2::Mul => a * b,
            Func2::Div => a / b,
            Func2::Rem => a % b,
            Func2::Pow => a.powf(b),
            Func2::Min => a.min(b),
            Func2::Max => a.max(b),
            Func2::Lt => bool_f(a < b),
            Func2::Le => bool_f(a <= b),
            Func2::Gt => bool_f(a > b),
            Func2::Ge => bool_f(a >= b),
            Func2::Eq => bool_f(a == b),
            Func2::Ne => bool_f(a != b),
            Func2::And => bool_f(truth(a) && truth(b)),
            Func2::Or => bool_f(truth(a) || truth(b)),
        }
    }
}

impl Tree {
    /// Reference evaluation, used to check the compiled [`Program`].
    #[cfg(test)]
    fn eval(&self, t: f64, i: f64) -> f64 {
        match self {
            Tree::Const(c) => *c,
            Tree::T => t,
            Tree::I => i,
            Tree::Unary(f, x) => f.apply(x.eval(t, i)),
            Tree::Binary(f, a, b) => f.apply(a.eval(t, i), b.eval(t, i)),
            Tree::If(c, a, b) => {
                if truth(c.eval(t, i)) {
                    a.eval(t, i)
                } else {
                    b.eval(t, i)
                }
            }
        }
    }

    /// Replaces `i` by `value` and folds every constant sub-tree.
    fn bind_i(&self, value: f64) -> Tree {
        match self {
            Tree::I => Tree::Const(value),
            Tree::Const(_) | Tree::T => self.clone(),
            Tree::Unary(f, x) => match x.bind_i(value) {
                Tree::Const(c) => Tree::Const(f.apply(c)),
                x => Tree::Unary(*f, Box::new(x)),
            },
            Tree::Binary(f, a, b) => match (a.bind_i(value), b.bind_i(value)) {
                (Tree::Const(a), Tree::Const(b)) => Tree::Const(f.apply(a, b)),
                (a, b) => Tree::Binary(*f, Box::new(a), Box::new(b)),
            },
            Tree::If(c, a, b) => match c.bind_i(value) {
                Tree::Const(c) if truth(c) => a.bind_i(value),
                Tree::Const(_) => b.bind_i(value),
                c => Tree::If(Box::new(c), Box::new(a.bind_i(value)), Box::new(b.bind_i(value))),
            },
        }
    }
}

impl Expr {
    /// Parses and compiles `text`.
    pub fn parse(text: &str) -> Result<Self, ExprError> {
        let err = |reason: String| ExprError {
            text: text.to_string(),
            reason,
        };
        let node =
            evalexpr::build_operator_tree::<DefaultNumericTypes>(text).map_err(|e| err(e.to_string()))?;
        let tree = compile(&node).map_err(err)?;
        let program = Program::compile(&tree).map_err(err)?;
        let expr = Expr {
            text: text.to_string(),
            tree,
            program,
        };
        // Reject what cannot produce a number anywhere: probe a few points.
        for (t, i) in [(0.0, 1.0), (1.0, 2.0), (37.5, 4.0)] {
            if expr.eval(t, i).is_nan() && !text.contains("nan") {
                return Err(err(format!("evaluates to NaN at t = {t}, i = {i}")));
            }
        }
        Ok(expr)
    }

    /// A constant expression.
    pub fn constant(value: f64) -> Self {
        Self {
            text: value.to_string(),
            tree: Tree::Const(value),
            program: Program {
                ops: vec![Op::Const(value)],
            },
        }
    }

    pub fn text(&self) -> &str {
        &self.text
    }

    /// f(t, i).
    #[inline]
    pub fn eval(&self, t_s: f64, i: f64) -> f64 {
        self.program.eval(t_s, i)
    }

    /// The expression for one vehicle, with `i` folded in.
    pub fn bind_vehicle(&self, index_1based: usize) -> Expr {
        let tree = self.tree.bind_i(index_1based as f64);
        // Folding never deepens the tree, so the program still fits the stack.
        let program = Program::compile(&tree).expect("a folded tree is no deeper than its source");
        Expr {
            text: self.text.clone(),
            tree,
            program,
        }
    }

    /// f(t, i) for vehicles `lanes_i` (1-based indices as f64), written into `out`.
    /// Returns the piece key: equal keys at two instants mean no discontinuous operation
    /// changed its outcome between them (for a monotone path in between, at the sampling
    /// resolution).
    pub fn eval_lanes(&self, t_s: f64, lanes_i: &[f64], out: &mut [f64], pool: &mut LanePool) -> u64 {
        let mut cx = LaneCtx {
            t: t_s,
            lanes_i,
            pool,
            key: 0xcbf2_9ce4_8422_2325,
        };
        match self.tree.eval_lanes(&mut cx) {
            LaneVal::Uniform(c) => out.fill(c),
            LaneVal::Lanes(v) => {
                out.copy_from_slice(&v);
                cx.pool.give(v);
            }
        }
        cx.key
    }

    /// The same expression with constant sub-trees folded.
    pub fn folded(&self) -> Expr {
        let tree = self.tree.fold();
        let program = Program::compile(&tree).expect("a folded tree is no deeper than its source");
        Expr {
            text: self.text.clone(),
            tree,
            program,
        }
    }

    /// `Some(c)` if the expression no longer depends on anything.
    pub fn as_constant(&self) -> Option<f64> {
        match self.tree {
            Tree::Const(c) => Some(c),
            _ => None,
        }
    }
}

fn compile(node: &Node<DefaultNumericTypes>) -> Result<Tree, String> {
    let children = node.children();
    let child = |k: usize| match children.get(k) {
        Some(c) => compile(c),
        None => Err(format!("`{}` is missing an operand", node.operator())),
    };
    let binary =
        |f: Func2| -> Result<Tree, String> { Ok(Tree::Binary(f, Box::new(child(0)?), Box::new(child(1)?))) };
    match node.operator() {
        Operator::RootNode => match children.len() {
            1 => child(0),
            0 => Err("the expression is empty".into()),
            _ => Err("more than one expression".into()),
        },
        Operator::Const { value } => match value {
            Value::Float(x) => Ok(Tree::Const(*x)),
            Value::Int(x) => Ok(Tree::Const(*x as f64)),
            Value::Boolean(b) => Ok(Tree::Const(bool_f(*b))),
            other => Err(format!("unsupported constant {other}")),
        },
        Operator::VariableIdentifierRead { identifier } => match identifier.as_str() {
            "t" => Ok(Tree::T),
            "i" => Ok(Tree::I),
            "pi" => Ok(Tree::Const(std::f64::consts::PI)),
            other => Err(format!("unknown variable `{other}` (use t, i or pi)")),
        },
        Operator::Neg => Ok(Tree::Unary(Func1::Neg, Box::new(child(0)?))),
        Operator::Not => Ok(Tree::Unary(Func1::Not, Box::new(child(0)?))),
        Operator::Add => binary(Func2::Add),
        Operator::Sub => binary(Func2::Sub),
        Operator::Mul => binary(Func2::Mul),
        Operator::Div => binary(Func2::Div),
        Operator::Mod => binary(Func2::Rem),
        Operator::Exp => binary(Func2::Pow),
        Operator::Lt => binary(Func2::Lt),
        Operator::Leq => binary(Func2::Le),
        Operator::Gt => binary(Func2::Gt),
        Operator::Geq => binary(Func2::Ge),
        Operator::Eq => binary(Func2::Eq),
        Operator::Neq => binary(Func2::Ne),
        Operator::And => binary(Func2::And),
        Operator::Or => binary(Func2::Or),
        Operator::FunctionIdentifier { identifier } => compile_call(identifier, children),
        other => Err(format!("operator `{other}` is not allowed in a profile")),
    }
}

fn compile_call(name: &str, children: &[Node<DefaultNumericTypes>]) -> Result<Tree, String> {
    // A call's single child is either the argument or a tuple of arguments.
    let args: Vec<&Node<DefaultNumericTypes>> = match children {
        [only] if matches!(only.operator(), Operator::Tuple) => only.children().iter().collect(),
        [only]
            if matches!(only.operator(), Operator::RootNode)
                && only.children().len() == 1
                && matches!(only.children()[0].operator(), Operator::Tuple) =>
        {
            only.children()[0].children().iter().collect()
        }
        [only] => vec![only],
        _ => return Err(format!("malformed call to `{name}`")),
    };
    let arity = |n: usize| {
        if args.len() == n {
            Ok(())
        } else {
            Err(format!("`{name}` takes {n} argument(s), got {}", args.len()))
        }
    };
    let unary = |f: Func1| -> Result<Tree, String> {
        arity(1)?;
        Ok(Tree::Unary(f, Box::new(compile(args[0])?)))
    };
    match name {
        "exp" => unary(Func1::Exp),
        "ln" => unary(Func1::Ln),
        "sqrt" => unary(Func1::Sqrt),
        "abs" => unary(Func1::Abs),
        "sin" => unary(Func1::Sin),
        "cos" => unary(Func1::Cos),
        "tan" => unary(Func1::Tan),
        "atan" => unary(Func1::Atan),
        "tanh" => unary(Func1::Tanh),
        "floor" => unary(Func1::Floor),
        "ceil" => unary(Func1::Ceil),
        "step" => unary(Func1::Step),
        "min" | "max" => {
            arity(2)?;
            let f = if name == "min" { Func2::Min } else { Func2::Max };
            Ok(Tree::Binary(
                f,
                Box::new(compile(args[0])?),
                Box::new(compile(args[1])?),
            ))
        }
        "if" => {
            arity(3)?;
            Ok(Tree::If(
                Box::new(compile(args[0])?),
                Box::new(compile(args[1])?),
                Box::new(compile(args[2])?),
            ))
        }
        other => Err(format!("unknown function `{other}`")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluates_like_the_formula() {
        let e = Expr::parse("(i+1)*cos(0.1*t) + 2*i*sin(0.2*t)").unwrap();
        for (t, i) in [(0.0_f64, 1.0_f64), (3.3, 2.0), (50.0, 4.0)] {
            let want = (i + 1.0) * (0.1 * t).cos() + 2.0 * i * (0.2 * t).sin();
            assert!((e.eval(t, i) - want).abs() < 1e-12);
        }
        assert_eq!(Expr::parse("1/2").unwrap().eval(0.0, 0.0), 0.5);
        assert_eq!(Expr::parse("2^3").unwrap().eval(0.0, 0.0), 8.0);
        assert_eq!(Expr::parse("-t").unwrap().eval(2.0, 0.0), -2.0);
    }

    #[test]
    fn piecewise_profiles_switch_at_their_time() {
        let e = Expr::parse("if(t <= 10, 1, 1 - 0.1*(i+1)*exp(-(t-10)))").unwrap();
        assert_eq!(e.eval(9.0, 1.0), 1.0);
        assert!((e.eval(10.0 + 1e-9, 1.0) - 0.8).abs() < 1e-6);
        assert!((e.eval(12.0, 3.0) - (1.0 - 0.4 * (-2.0f64).exp())).abs() < 1e-12);
        let s = Expr::parse("step(t - 5) * 2").unwrap();
        assert_eq!((s.eval(4.9, 0.0), s.eval(5.0, 0.0)), (0.0, 2.0));
        let m = Expr::parse("max(min(t, 3), 1) + (t > 2 && t < 4)").unwrap();
        assert_eq!(
            (m.eval(0.0, 0.0), m.eval(2.5, 0.0), m.eval(10.0, 0.0)),
            (1.0, 3.5, 3.0)
        );
    }

    #[test]
    fn binding_the_vehicle_folds_constants_without_changing_values() {
        let e = Expr::parse("if(i > 2, 5*i, t) + 2*i").unwrap();
        let bound = e.bind_vehicle(3);
        assert_eq!(bound.as_constant(), Some(21.0));
        let bound1 = e.bind_vehicle(1);
        assert_eq!(bound1.as_constant(), None);
        assert_eq!(bound1.eval(7.0, 99.0), e.eval(7.0, 1.0));
    }

    #[test]
    fn program_evaluates_like_the_tree() {
        for text in [
            "if(t <= 10, 1, 1 - 0.1*(i+1)*exp(-(t-10)))",
            "(i+1)*cos(0.1*t) + 2*i*sin(0.2*t)",
            "if(t < 5 || i == 2, min(t, i) ^ 2, if(t > 20, -t % 7, tanh(t - 10)))",
            "!(t > 3) * step(i - 2) + abs(-t) + sqrt(t) + ln(1 + t) + floor(t) + ceil(t) + atan(t) + tan(0.1*t)",
        ] {
            let e = Expr::parse(text).unwrap();
            for i in 1..=4 {
                let b = e.bind_vehicle(i);
                for k in 0..300 {
                    let t = k as f64 * 0.1;
                    let want = e.tree.eval(t, i as f64);
                    assert_eq!(e.eval(t, i as f64).to_bits(), want.to_bits(), "{text} at t={t}, i={i}");
                    let folded = b.eval(t, 0.0);
                    assert!((folded - want).abs() <= 1e-12 * want.abs().max(1.0), "{text} folded at t={t}, i={i}");
                }
            }
        }
    }

    #[test]
    fn lane_evaluation_equals_scalar_evaluation() {
        let lanes: Vec<f64> = (1..=7).map(|i| i as f64).collect();
        let mut pool = LanePool::default();
        for text in [
            "if(t <= 10, 1, 1 - 0.1*(i+1)*exp(-(t-10)))",
            "(i+1)*cos(0.1*t) + 2*i*sin(0.2*t)",
            "if(i > 3, t, -t) + if(t > 5, i, 2)",
            "3",
            "t*t",
        ] {
            let e = Expr::parse(text).unwrap().folded();
            let mut out = vec![0.0; lanes.len()];
            for k in 0..50 {
                let t = k as f64 * 0.5;
                e.eval_lanes(t, &lanes, &mut out, &mut pool);
                for (i, got) in lanes.iter().zip(&out) {
                    assert_eq!(got.to_bits(), e.eval(t, *i).to_bits(), "{text} at t={t}, i={i}");
                }
            }
        }
        // Steady state reuses buffers.
        assert!(pool.free.len() <= 4);
    }

    #[test]
    fn unreadable_expressions_name_the_reason() {
        for (text, needle) in [
            ("1 +", ""),
            ("x * 2", "unknown variable `x`"),
            ("foo(t)", "unknown function `foo`"),
            ("a = 3", "not allowed"),
            ("if(t, 1)", "takes 3"),
            ("sqrt(-1 - t*t)", "NaN"),
        ] {
            let err = Expr::parse(text).unwrap_err();
            assert!(err.to_string().contains(needle), "{text}: {err}");
            assert_eq!(err.text, text);
        }
    }
}
