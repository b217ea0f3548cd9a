//! One printer of a [`super::machine::Machine`]'s cycle for both languages: a [`Syntax`] says how ST or C
//! spells literals, operators and control flow, and the caller says how a variable is
//! named (C reaches the state through a pointer). [`super::st`] and [`super::c`] add
//! only their declarations.

use super::machine::{real_literal, Expr, Op, Stmt, Ty, Value};

/// How a language spells what the cycle uses.
pub struct Syntax {
    /// `TRUE`/`true`, `FALSE`/`false`.
    pub bools: [&'static str; 2],
    /// Type names of LREAL/double, INT/int, BOOL/bool.
    pub types: [&'static str; 3],
    /// Array literal brackets.
    pub array: [&'static str; 2],
    /// Logical and, logical not (prefix).
    pub and_not: [&'static str; 2],
    /// Assignment operator.
    pub assign: &'static str,
    /// `IF `…` THEN`, `ELSE`, `END_IF;`.
    pub if_: [&'static str; 4],
    /// `WHILE `…` DO`, `END_WHILE;`.
    pub while_: [&'static str; 3],
}

impl Syntax {
    /// A type name.
    pub fn ty(&self, t: Ty) -> &'static str {
        match t {
            Ty::Real => self.types[0],
            Ty::Int => self.types[1],
            Ty::Bool => self.types[2],
        }
    }

    fn boolean(&self, b: bool) -> String {
        self.bools[usize::from(!b)].to_string()
    }

    /// A value (scalar or array literal).
    pub fn value(&self, v: &Value) -> String {
        let list =
            |items: Vec<String>| format!("{}{}{}", self.array[0], items.join(", "), self.array[1]);
        match v {
            Value::Real(x) => real_literal(*x),
            Value::Int(i) => i.to_string(),
            Value::Bool(b) => self.boolean(*b),
            Value::Reals(xs) => list(xs.iter().map(|x| real_literal(*x)).collect()),
            Value::Bools(xs) => list(xs.iter().map(|b| self.boolean(*b)).collect()),
        }
    }

    /// An expression, variables named by `name`.
    pub fn expr(&self, e: &Expr, name: &dyn Fn(&str) -> String) -> String {
        match e {
            Expr::Real(x) => real_literal(*x),
            Expr::Int(i) => i.to_string(),
            Expr::Bool(b) => self.boolean(*b),
            Expr::Var(n) => name(n),
            Expr::Index(n, i) => format!("{}[{}]", name(n), self.expr(i, name)),
            Expr::Not(a) => format!("{}({})", self.and_not[1], self.expr(a, name)),
            Expr::Bin(op, a, b) => {
                let o = match op {
                    Op::Add => "+",
                    Op::Sub => "-",
                    Op::Mul => "*",
                    Op::Div => "/",
                    Op::Lt => "<",
                    Op::Le => "<=",
                    Op::Ge => ">=",
                    Op::Gt => ">",
                    Op::And => self.and_not[0],
                };
                format!("({} {o} {})", self.expr(a, name), self.expr(b, name))
            }
        }
    }

    /// The line that opens a block on condition `c` (`if (c) {`, `WHILE c DO`): the
    /// condition between the two words of `around`, after `pad`.
    fn head(
        &self,
        out: &mut String,
        pad: &str,
        around: [&str; 2],
        c: &Expr,
        name: &dyn Fn(&str) -> String,
    ) {
        out.push_str(&format!(
            "{pad}{}{}{}\n",
            around[0],
            self.expr(c, name),
            around[1]
        ));
    }

    /// Statements at indentation `depth`, appended to `out`.
    pub fn stmts(&self, out: &mut String, s: &[Stmt], depth: usize, name: &dyn Fn(&str) -> String) {
        let pad = "    ".repeat(depth);
        for st in s {
            match st {
                Stmt::Set(n, e) => out.push_str(&format!(
                    "{pad}{}{}{};\n",
                    name(n),
                    self.assign,
                    self.expr(e, name)
                )),
                Stmt::If(c, a, b) => {
                    self.head(out, &pad, [self.if_[0], self.if_[1]], c, name);
                    self.stmts(out, a, depth + 1, name);
                    if !b.is_empty() {
                        out.push_str(&format!("{pad}{}\n", self.if_[2]));
                        self.stmts(out, b, depth + 1, name);
                    }
                    out.push_str(&format!("{pad}{}\n", self.if_[3]));
                }
                Stmt::While(c, b) => {
                    self.head(out, &pad, [self.while_[0], self.while_[1]], c, name);
                    self.stmts(out, b, depth + 1, name);
                    out.push_str(&format!("{pad}{}\n", self.while_[2]));
                }
            }
        }
    }
}
