//! The `sequence` law's state machine as a PLC or a microcontroller runs it, described
//! once: its constants (the steps, triggers, ramps, `t_c`) and its cycle as a small
//! structured program ([`Stmt`]) that [`super::st`] prints as IEC 61131-3 Structured Text
//! and [`super::c`] as C. Neither printer knows the algorithm; both print this one.
//!
//! The cycle is [`crate::law::LawState`]'s rule evaluated at the controller's cycle
//! instants: every step whose trigger is due (`at_t <= t`, or the position past `at_y`
//! in the direction of motion) fires in order, each starting a ramp from the opening of
//! that instant to its `u` over its `ramp` (0: at once). The ramp is evaluated in
//! `LawState`'s arithmetic (slope `(u1 - u0) / ((t0 + ramp) - t0)`, opening clamped to
//! [0, 1]), so a sampled `LawState` and the exported code give the same command.
//! `enable = FALSE` closes the throttle and re-arms the first step. The block keeps its
//! own clock from the cycle period `dt` (the first enabled cycle is `t = 0`, then `dt`,
//! `2 dt`, ...) and commands the direction valve (`valve_cmd`) as well as the throttle.

use crate::error::InputError;
use crate::experiment::Experiment;
use crate::law::{Law, SeqStep, Trigger};

/// The role of a variable of the exported block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Read each cycle from the caller.
    Input,
    /// The command returned each cycle.
    Output,
    /// Kept between cycles.
    State,
    /// Scratch within one cycle.
    Local,
    /// A constant of the law.
    Const,
}

/// A variable's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ty {
    /// 64-bit float (`LREAL`, `double`).
    Real,
    /// Integer (`INT`, `int`).
    Int,
    /// Boolean (`BOOL`, `bool`).
    Bool,
}

/// A value: scalar or constant array.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A real.
    Real(f64),
    /// An integer.
    Int(i64),
    /// A boolean.
    Bool(bool),
    /// An array of reals.
    Reals(Vec<f64>),
    /// An array of booleans.
    Bools(Vec<bool>),
}

/// One variable: name, role, type, initial or constant value, meaning.
#[derive(Debug, Clone, PartialEq)]
pub struct Var {
    /// Name (valid in ST and C).
    pub name: &'static str,
    /// Role.
    pub role: Role,
    /// Type of a scalar or of an array's elements.
    pub ty: Ty,
    /// Initial value (state, local) or value (constant); `None` for inputs and outputs.
    pub value: Option<Value>,
    /// What it is, for the comments of the generated code.
    pub doc: String,
}

/// A binary operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*`
    Mul,
    /// `/`
    Div,
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>=`
    Ge,
    /// `>`
    Gt,
    /// logical and
    And,
}

/// An expression.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// A real literal.
    Real(f64),
    /// An integer literal.
    Int(i64),
    /// A boolean literal.
    Bool(bool),
    /// A scalar variable.
    Var(&'static str),
    /// Element of a constant array, 0-based.
    Index(&'static str, Box<Expr>),
    /// A binary operation.
    Bin(Op, Box<Expr>, Box<Expr>),
    /// Logical negation.
    Not(Box<Expr>),
}

/// A statement.
#[derive(Debug, Clone, PartialEq)]
pub enum Stmt {
    /// `name := expr`.
    Set(&'static str, Expr),
    /// `IF c THEN a ELSE b END_IF` (`b` may be empty).
    If(Expr, Vec<Stmt>, Vec<Stmt>),
    /// `WHILE c DO body END_WHILE`.
    While(Expr, Vec<Stmt>),
}

/// The exported law: its variables and its cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct Machine {
    /// Inputs, output, state, locals and constants, in declaration order.
    pub vars: Vec<Var>,
    /// The body of one cycle.
    pub cycle: Vec<Stmt>,
    /// Where the law came from, for the header comment.
    pub source: String,
    /// The law in its experiment-file form, for the header comment.
    pub summary: Vec<String>,
}

fn v(name: &'static str) -> Expr {
    Expr::Var(name)
}
fn r(x: f64) -> Expr {
    Expr::Real(x)
}
fn bin(op: Op, a: Expr, b: Expr) -> Expr {
    Expr::Bin(op, Box::new(a), Box::new(b))
}
fn at(name: &'static str, i: Expr) -> Expr {
    Expr::Index(name, Box::new(i))
}
fn set(name: &'static str, e: Expr) -> Stmt {
    Stmt::Set(name, e)
}

/// `u := ramp(t)` clamped to [0, 1], as `LawState::u` evaluates its schedule.
fn opening_now() -> Vec<Stmt> {
    vec![
        Stmt::If(
            bin(
                Op::And,
                bin(Op::Gt, v("tr"), r(0.0)),
                bin(Op::Lt, v("t"), bin(Op::Add, v("t0"), v("tr"))),
            ),
            vec![set(
                "u",
                bin(
                    Op::Add,
                    v("u0"),
                    bin(Op::Mul, v("sl"), bin(Op::Sub, v("t"), v("t0"))),
                ),
            )],
            vec![set("u", v("u1"))],
        ),
        Stmt::If(bin(Op::Lt, v("u"), r(0.0)), vec![set("u", r(0.0))], vec![]),
        Stmt::If(bin(Op::Gt, v("u"), r(1.0)), vec![set("u", r(1.0))], vec![]),
    ]
}

impl Machine {
    /// The machine of a `sequence` law run in the direction `valve`.
    pub fn new(steps: &[SeqStep], valve: i8, t_c: Option<f64>, source: &str) -> Machine {
        let n = steps.len();
        let dir = if valve >= 0 { 1.0 } else { -1.0 };
        let is_time: Vec<bool> = steps
            .iter()
            .map(|s| matches!(s.trigger, Trigger::AtTime(_)))
            .collect();
        let trigger: Vec<f64> = steps
            .iter()
            .map(|s| match s.trigger {
                Trigger::AtTime(t) | Trigger::AtPosition(t) => t,
            })
            .collect();
        let real = |name, role, x: f64, doc: &str| Var {
            name,
            role,
            ty: Ty::Real,
            value: Some(Value::Real(x)),
            doc: doc.into(),
        };
        let mut vars = vec![
            Var { name: "dt", role: Role::Input, ty: Ty::Real, value: None, doc: "the controller's cycle period, s (the law keeps its own clock: t = cycles since enable rose times dt)".into() },
            Var { name: "y", role: Role::Input, ty: Ty::Real, value: None, doc: "position reading, m".into() },
            Var { name: "enable", role: Role::Input, ty: Ty::Bool, value: None, doc: "run the law; FALSE closes the throttle and re-arms the first step".into() },
            Var { name: "u_cmd", role: Role::Output, ty: Ty::Real, value: None, doc: "throttle command, relative opening 0..1".into() },
            Var { name: "valve_cmd", role: Role::Output, ty: Ty::Int, value: Some(Value::Int(0)), doc: "direction valve command: VALVE (1 extend, -1 retract) while enabled, 0 while disabled (map 0 to the valve's rest state)".into() },
            Var { name: "n_cycle", role: Role::State, ty: Ty::Real, value: Some(Value::Real(0.0)), doc: "enabled cycles since enable rose (a whole number, exact in a 64-bit real up to 2^53)".into() },
            real("t", Role::State, 0.0, "time since the motion started (enable rose), s: n_cycle * dt"),
            Var { name: "next_step", role: Role::State, ty: Ty::Int, value: Some(Value::Int(0)), doc: "index of the next step to fire (N_STEPS: all fired)".into() },
            real("t0", Role::State, 0.0, "start of the current ramp, s"),
            real("u0", Role::State, 0.0, "opening at the start of the current ramp"),
            real("u1", Role::State, 0.0, "target opening of the current ramp"),
            real("tr", Role::State, 0.0, "duration of the current ramp, s (0: at once)"),
            real("sl", Role::State, 0.0, "slope of the current ramp, 1/s"),
            real("u", Role::State, 0.0, "opening now"),
            Var { name: "busy", role: Role::Local, ty: Ty::Bool, value: Some(Value::Bool(false)), doc: "a step fired in this pass".into() },
            Var { name: "due", role: Role::Local, ty: Ty::Bool, value: Some(Value::Bool(false)), doc: "the armed step's trigger is due".into() },
            Var { name: "N_STEPS", role: Role::Const, ty: Ty::Int, value: Some(Value::Int(n as i64)), doc: "number of steps".into() },
            real("DIR", Role::Const, dir, "direction of motion (1 up, -1 down): position triggers fire when DIR * (y - level) >= 0"),
            Var { name: "VALVE", role: Role::Const, ty: Ty::Int, value: Some(Value::Int(if valve >= 0 { 1 } else { -1 })), doc: "the run's direction valve: 1 extend, -1 retract".into() },
            Var { name: "IS_TIME", role: Role::Const, ty: Ty::Bool, value: Some(Value::Bools(is_time)), doc: "step triggered by time (TRUE, at_t) or by position (FALSE, at_y)".into() },
            Var { name: "TRIGGER", role: Role::Const, ty: Ty::Real, value: Some(Value::Reals(trigger)), doc: "at_t (s) or at_y (m) of each step".into() },
            Var { name: "TARGET", role: Role::Const, ty: Ty::Real, value: Some(Value::Reals(steps.iter().map(|s| s.u).collect())), doc: "target opening u of each step".into() },
            Var { name: "RAMP", role: Role::Const, ty: Ty::Real, value: Some(Value::Reals(steps.iter().map(|s| s.ramp).collect())), doc: "ramp time of each step, s".into() },
        ];
        if let Some(tc) = t_c {
            vars.push(real(
                "T_C",
                Role::Const,
                tc,
                "full-stroke time of the throttle valve, s (the design's speed limit)",
            ));
        }
        let fire = vec![
            set("u0", v("u")),
            set("t0", v("t")),
            set("u1", at("TARGET", v("next_step"))),
            set("tr", at("RAMP", v("next_step"))),
            Stmt::If(
                bin(Op::Gt, v("tr"), r(0.0)),
                vec![set(
                    "sl",
                    bin(
                        Op::Div,
                        bin(Op::Sub, v("u1"), v("u0")),
                        bin(Op::Sub, bin(Op::Add, v("t0"), v("tr")), v("t0")),
                    ),
                )],
                vec![set("sl", r(0.0))],
            ),
            set("next_step", bin(Op::Add, v("next_step"), Expr::Int(1))),
        ];
        let mut fire = fire;
        fire.extend(opening_now());
        fire.push(set("busy", Expr::Bool(true)));
        let pass = vec![
            set("busy", Expr::Bool(false)),
            Stmt::If(
                bin(Op::Lt, v("next_step"), v("N_STEPS")),
                vec![
                    Stmt::If(
                        at("IS_TIME", v("next_step")),
                        vec![set(
                            "due",
                            bin(Op::Le, at("TRIGGER", v("next_step")), v("t")),
                        )],
                        vec![set(
                            "due",
                            bin(
                                Op::Ge,
                                bin(
                                    Op::Mul,
                                    v("DIR"),
                                    bin(Op::Sub, v("y"), at("TRIGGER", v("next_step"))),
                                ),
                                r(0.0),
                            ),
                        )],
                    ),
                    Stmt::If(v("due"), fire, vec![]),
                ],
                vec![],
            ),
        ];
        // The law's clock: the cycle's instant from the count of enabled cycles (a sum of
        // dt would drift by rounding; a product of whole numbers and dt does not).
        let mut run = vec![set("t", bin(Op::Mul, v("n_cycle"), v("dt")))];
        run.extend(opening_now());
        run.push(set("busy", Expr::Bool(true)));
        run.push(Stmt::While(v("busy"), pass));
        run.push(set("n_cycle", bin(Op::Add, v("n_cycle"), r(1.0))));
        run.push(set("valve_cmd", v("VALVE")));
        let reset = vec![
            set("n_cycle", r(0.0)),
            set("t", r(0.0)),
            set("valve_cmd", Expr::Int(0)),
            set("next_step", Expr::Int(0)),
            set("t0", r(0.0)),
            set("u0", r(0.0)),
            set("u1", r(0.0)),
            set("tr", r(0.0)),
            set("sl", r(0.0)),
            set("u", r(0.0)),
        ];
        let cycle = vec![
            Stmt::If(Expr::Not(Box::new(v("enable"))), reset, run),
            set("u_cmd", v("u")),
        ];
        let mut summary = vec![format!("valve = {valve}")];
        if let Some(tc) = t_c {
            summary.push(format!("t_c = {tc:?}"));
        }
        for (i, s) in steps.iter().enumerate() {
            let p: Vec<String> = s
                .params()
                .iter()
                .map(|(k, x)| format!("{k} = {x:?}"))
                .collect();
            summary.push(format!("step {}: {}", i + 1, p.join(", ")));
        }
        Machine {
            vars,
            cycle,
            source: source.into(),
            summary,
        }
    }

    /// The machine of an experiment's law, which must be a `sequence` (what `pneuhyd
    /// design` writes).
    pub fn from_experiment(exp: &Experiment, source: &str) -> Result<Machine, InputError> {
        match &exp.law {
            Law::Sequence { steps, t_c } => Ok(Machine::new(steps, exp.run.valve, *t_c, source)),
            other => Err(InputError::new(format!(
                "law: kind '{}' cannot be exported: only a 'sequence' law (what `pneuhyd design` writes) is a controller state machine",
                other.kind()
            ))),
        }
    }

    /// The variables of a role, in declaration order.
    /// The largest integer the cycle holds: `next_step` runs up to `N_STEPS`. The
    /// printers size their integer type by it (IEC 61131-3's `INT` and C's `int` are only
    /// sure to hold 16 bits).
    pub fn max_int(&self) -> i64 {
        self.vars
            .iter()
            .filter_map(|v| match v.value {
                Some(Value::Int(i)) => Some(i.abs()),
                _ => None,
            })
            .max()
            .unwrap_or(0)
    }

    /// The names of every variable, input and constant of the cycle.
    pub fn names(&self) -> Vec<&'static str> {
        self.vars.iter().map(|v| v.name).collect()
    }

    pub fn vars_of(&self, role: Role) -> impl Iterator<Item = &Var> {
        self.vars.iter().filter(move |x| x.role == role)
    }

    /// The role of a variable name (every name in the cycle is declared).
    pub fn role(&self, name: &str) -> Role {
        self.vars
            .iter()
            .find(|x| x.name == name)
            .map(|x| x.role)
            .unwrap_or_else(|| panic!("undeclared variable {name}"))
    }
}

/// A real literal that round-trips exactly (shortest representation) in C and in ST,
/// always with a decimal point in the mantissa (IEC 61131-3 requires one).
pub fn real_literal(x: f64) -> String {
    let s = format!("{x:?}");
    match s.split_once('e') {
        Some((m, e)) => {
            let m = if m.contains('.') {
                m.to_string()
            } else {
                format!("{m}.0")
            };
            format!("{m}E{e}")
        }
        None => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn real_literals_round_trip_and_keep_a_decimal_point() {
        for x in [
            0.0,
            1.0,
            0.1,
            1e-5,
            2.5e-7,
            123456789.0,
            1e21,
            -0.03,
            0.12999999999999998,
        ] {
            let s = real_literal(x);
            assert!(s.contains('.'), "{s}");
            assert_eq!(s.parse::<f64>().unwrap(), x, "{s}");
        }
    }

    #[test]
    fn every_name_in_the_cycle_is_declared() {
        let steps = [SeqStep {
            trigger: Trigger::AtTime(0.0),
            u: 0.8,
            ramp: 0.1,
        }];
        let m = Machine::new(&steps, 1, Some(0.03), "test");
        fn walk_e(m: &Machine, e: &Expr) {
            match e {
                Expr::Var(n) | Expr::Index(n, _) => {
                    m.role(n);
                }
                _ => {}
            }
            match e {
                Expr::Index(_, i) | Expr::Not(i) => walk_e(m, i),
                Expr::Bin(_, a, b) => {
                    walk_e(m, a);
                    walk_e(m, b);
                }
                _ => {}
            }
        }
        fn walk(m: &Machine, s: &[Stmt]) {
            for st in s {
                match st {
                    Stmt::Set(n, e) => {
                        assert_ne!(m.role(n), Role::Const);
                        assert_ne!(m.role(n), Role::Input);
                        walk_e(m, e);
                    }
                    Stmt::If(c, a, b) => {
                        walk_e(m, c);
                        walk(m, a);
                        walk(m, b);
                    }
                    Stmt::While(c, b) => {
                        walk_e(m, c);
                        walk(m, b);
                    }
                }
            }
        }
        walk(&m, &m.cycle);
    }
}
