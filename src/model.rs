//! The rig's equations of motion (docs/model.md): right-hand side, analytic Jacobian, the
//! valve and throttle flow laws, the initial static balance and the end-stop force test.
//!
//! This is the only place where the physics is written down; the integrator, the
//! fitter and the designer all evaluate it through [`Model`].

use crate::integrator::{Factor, Lu};
use crate::params::Rig;
use nalgebra::{SMatrix, SVector};

/// State vector `(y, v, p_h1, p_h2, p_p1, p_p2)`.
pub type State = SVector<f64, 6>;
/// 6×6 Jacobian of the right-hand side.
pub type Jac = SMatrix<f64, 6, 6>;

/// Index of the position in the state.
pub const Y: usize = 0;
/// Index of the velocity.
pub const V: usize = 1;
/// Index of the pressure in hydraulic chamber H1.
pub const PH1: usize = 2;
/// Index of the pressure in hydraulic chamber H2.
pub const PH2: usize = 3;
/// Index of the pressure in pneumatic chamber P1.
pub const PP1: usize = 4;
/// Index of the pressure in pneumatic chamber P2.
pub const PP2: usize = 5;

/// Whether the mobile assembly moves or rests against an end stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Free motion.
    Free,
    /// Held at `y = 0` (force pushes down).
    AtBottom,
    /// Held at `y = stroke` (force pushes up).
    AtTop,
}

/// Constants derived once from a rig so the right-hand side does no repeated work.
#[derive(Debug, Clone, Copy)]
pub struct Model {
    /// The rig.
    pub rig: Rig,
    /// Direction valve position: `1` extend, `-1` retract.
    pub valve: i8,
    /// Upstream pressure feeding P1 (`p_a` extending, `p_0` retracting).
    src1: f64,
    /// Pressure P2 vents to (`p_0` extending, `p_a` retracting).
    sink2: f64,
    /// `K S_nP / sqrt(T_a)`.
    c_valve: f64,
    /// `S_nH sqrt(2 / rho)`.
    c_throttle: f64,
    /// `R T_a`.
    rt: f64,
    /// `1 / m_r`.
    inv_m: f64,
    flow: FlowLaw,
    /// Free air entrained in the oil (an effect of real rigs, off by default).
    air: Option<EntrainedAir>,
    /// No friction, no leakage, no entrained air and a stiff supply: the base model of the reference
    /// scenarios, whose right-hand side skips those three tests ([`Model::rhs`]). Like
    /// the other derived constants, it holds for the `rig` the model was built with.
    plain: bool,
}

/// Free air entrained in the oil: bubbles that make the effective bulk modulus depend on
/// the pressure. Real rigs have it, the base model (constant `e_oil`) does not; it
/// is the rig parameter `air_fraction` of docs/effects.md (`a` below, at `p_ref = p_0`,
/// compressed adiabatically with `n = chi`), off by default.
///
/// With `a` the volume of free air per volume of oil at the reference pressure `p_ref`,
/// the bubbles compressed polytropically (`p V^n` constant) and the oil with modulus
/// `E_oil`, the mixture's modulus `E = -V dp/dV` is, to first order in `a`,
///
/// ```text
/// E(p) = E_oil / (1 + g(p)),    g(p) = a (p_ref / p)^(1/n) E_oil / (n p)
/// ```
///
/// so `E -> E_oil` as `a -> 0` or `p -> infinity`, and `E -> 0` as `p -> 0`. Below
/// `p = 0` (never admissible) `E = 0`, which keeps `E` and `dE/dp` continuous.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EntrainedAir {
    /// Free-air volume per oil volume at `p_ref`, `a >= 0`.
    pub fraction: f64,
    /// Reference pressure of `fraction`, Pa absolute.
    pub p_ref: f64,
    /// Polytropic exponent of the bubbles' compression, `n >= 1`.
    pub n: f64,
}

impl EntrainedAir {
    /// Air fraction `a` measured at the rig's atmospheric pressure, compressed
    /// adiabatically with the rig's `chi` (fast pressure changes).
    pub fn for_rig(fraction: f64, rig: &Rig) -> EntrainedAir {
        EntrainedAir {
            fraction,
            p_ref: rig.p_0,
            n: rig.chi,
        }
    }

    /// The effective modulus `E(p)` and its derivative `dE/dp` for an oil modulus `e_oil`.
    ///
    /// `dE/dp = E (1 + 1/n) g / (p (1 + g))`, from `dg/dp = -(1 + 1/n) g / p`.
    #[inline]
    pub fn modulus(&self, e_oil: f64, p: f64) -> (f64, f64) {
        if self.fraction == 0.0 {
            return (e_oil, 0.0);
        }
        if p <= 0.0 {
            return (0.0, 0.0);
        }
        let g = self.fraction * (self.p_ref / p).powf(1.0 / self.n) * e_oil / (self.n * p);
        let e = e_oil / (1.0 + g);
        (e, e * (1.0 + 1.0 / self.n) * g / (p * (1.0 + g)))
    }

    /// `integral of dp / E(p)` from `p_1` to `p_2` without the oil's own term
    /// `(p_2 - p_1) / E_oil`: `a ((p_ref / p_1)^(1/n) - (p_ref / p_2)^(1/n))`.
    pub fn compliance_integral(&self, p_1: f64, p_2: f64) -> f64 {
        if self.fraction == 0.0 {
            return 0.0;
        }
        let k = 1.0 / self.n;
        self.fraction * ((self.p_ref / p_1).powf(k) - (self.p_ref / p_2).powf(k))
    }
}

/// The valve's normalised flow function `N(z)` with its constants.
#[derive(Debug, Clone, Copy)]
pub struct FlowLaw {
    chi: f64,
    b: f64,
    /// `1 / chi`: `z^e1 = (z^(1/chi))^2` and `z^e2 = z z^(1/chi)`.
    inv_chi: f64,
    e1: f64,
    e2: f64,
    inv_psi_b: f64,
    z_lam: f64,
    n_lam: f64,
    slope_lam: f64,
    /// The constants of [`FlowLaw::dn_dchi`], set once: `∂ψ(b)/∂chi`, `N(z_lam)`'s
    /// derivatives by `chi` and `z_lam`, and `d ln K/d chi` of the valve coefficient.
    dpsi_b: f64,
    dn_lam: (f64, f64),
    dlnk: f64,
}

impl FlowLaw {
    /// Builds `N(z)` for an adiabatic exponent and a linear threshold `z_lam`.
    pub fn new(chi: f64, z_lam: f64) -> FlowLaw {
        let b = (2.0 / (chi + 1.0)).powf(chi / (chi - 1.0));
        let e1 = 2.0 / chi;
        let e2 = (chi + 1.0) / chi;
        let (pb, _, _) = Self::psi(b, 1.0 / chi);
        let psi_b = pb;
        let mut law = FlowLaw {
            chi,
            b,
            inv_chi: 1.0 / chi,
            e1,
            e2,
            inv_psi_b: 1.0 / psi_b,
            z_lam,
            n_lam: 0.0,
            slope_lam: 0.0,
            dpsi_b: 0.0,
            dn_lam: (0.0, 0.0),
            dlnk: 0.5
                * (1.0 / chi
                    - 1.0 / (chi - 1.0)
                    - 2.0 * (2.0 / (chi + 1.0)).ln() / ((chi - 1.0) * (chi - 1.0))),
        };
        law.dpsi_b = law.dpsi_dchi(b);
        if z_lam > b {
            let (n, dn) = law.subsonic(z_lam);
            law.n_lam = n;
            law.dn_lam = (law.subsonic_dchi(z_lam).0, dn);
        } else {
            law.n_lam = 1.0;
        }
        law.slope_lam = law.n_lam / (1.0 - z_lam);
        law
    }

    /// The critical pressure ratio `b` (0.528 for air).
    pub fn critical_ratio(&self) -> f64 {
        self.b
    }

    /// The constant that makes `N` continuous at `b` (3.864 for air).
    pub fn continuity_constant(&self) -> f64 {
        self.inv_psi_b.sqrt()
    }

    /// `psi(z) = z^e1 - z^e2` (unclamped) with `z^e1` and `z^e2`, from one `powf`: the
    /// exponents `e1 = 2 / chi` and `e2 = 1 + 1 / chi` share the base `s = z^(1/chi)`,
    /// `z^e1 = s^2` and `z^e2 = z s`. Each power is within about two ulp of the
    /// correctly rounded one, as with two `powf` calls (test
    /// `one_pow_flow_law_matches_the_two_pow_form`); `powf` was 40 % of the right-hand side
    /// on the subsonic branch.
    #[inline]
    fn psi(z: f64, inv_chi: f64) -> (f64, f64, f64) {
        let s = z.powf(inv_chi);
        let (a, c) = (s * s, z * s);
        (a - c, a, c)
    }

    /// Subsonic branch `sqrt(psi(z) / psi(b))` and its derivative. Not inlined: the
    /// branch with the `powf` is the rarer one on most runs (settled chambers sit on the
    /// linear branch near `z = 1`), and a call costs little beside a `powf`.
    #[inline(never)]
    fn subsonic(&self, z: f64) -> (f64, f64) {
        let (psi, a, c) = Self::psi(z, self.inv_chi);
        let psi = psi.max(0.0);
        let n = (psi * self.inv_psi_b).sqrt();
        // dN/dz = psi'(z) / (2 psi(b) N), psi'(z) = (e1 z^e1 - e2 z^e2) / z: one division.
        let dn = if n > 0.0 {
            0.5 * (self.e1 * a - self.e2 * c) * self.inv_psi_b / (z * n)
        } else {
            0.0
        };
        (n, dn)
    }

    /// `(∂N/∂chi, N)` at fixed `z` (`0 <= z <= 1`): the flow function's derivative by
    /// its exponent (with [`FlowLaw::dn_dzlam`], by its threshold), for the sensitivities
    /// of those two rig parameters.
    ///
    /// On the subsonic branch `N² = ψ(z)/ψ(b)` with `∂ψ/∂chi = ln z (z^e2 − 2 z^e1)/chi²`
    /// at fixed `z`; `ψ(b)` moves only through the exponents, since `b` maximises `ψ`
    /// (`ψ'(b) = 0`: the critical ratio's own motion is of second order). On the linear
    /// branch `N = N(z_lam) (1 − z)/(1 − z_lam)`, so both parameters act through `N(z_lam)`
    /// (constants of the law) and `z_lam` also through the slope. Choked (`z <= b`),
    /// `N = 1` depends on neither.
    pub fn dn_dchi(&self, z: f64) -> (f64, f64) {
        if z > self.z_lam {
            let w = (1.0 - z) / (1.0 - self.z_lam);
            (w * self.dn_lam.0, self.slope_lam * (1.0 - z))
        } else if z > self.b {
            self.subsonic_dchi(z)
        } else {
            (0.0, 1.0)
        }
    }

    /// `∂N/∂z_lam` at fixed `z` (see [`FlowLaw::dn_dchi`]): only the linear branch moves.
    pub fn dn_dzlam(&self, z: f64) -> f64 {
        if z > self.z_lam {
            let w = (1.0 - z) / (1.0 - self.z_lam);
            w * (self.dn_lam.1 + self.n_lam / (1.0 - self.z_lam))
        } else {
            0.0
        }
    }

    /// `∂ψ/∂chi` at fixed `z`.
    fn dpsi_dchi(&self, z: f64) -> f64 {
        let (_, a, c) = Self::psi(z, self.inv_chi);
        z.ln() * (c - 2.0 * a) * self.inv_chi * self.inv_chi
    }

    /// `(∂N/∂chi, N)` of the subsonic branch at fixed `z` (see
    /// [`FlowLaw::dn_dchi`]): `2 N ∂N = (∂ψ(z) − N² ∂ψ(b)) / ψ(b)`, from one
    /// `powf` and one `ln`.
    fn subsonic_dchi(&self, z: f64) -> (f64, f64) {
        let (psi, a, c) = Self::psi(z, self.inv_chi);
        let n = (psi.max(0.0) * self.inv_psi_b).sqrt();
        if n <= 0.0 {
            return (0.0, n);
        }
        let dpsi = z.ln() * (c - 2.0 * a) * self.inv_chi * self.inv_chi;
        (0.5 * (dpsi - n * n * self.dpsi_b) * self.inv_psi_b / n, n)
    }

    /// `d ln K/d chi` of the valve's flow coefficient `K(chi)` (docs/model.md):
    /// `(1/chi − 1/(chi − 1) − 2 ln(2/(chi + 1))/(chi − 1)²)/2`.
    pub fn dlnk_dchi(&self) -> f64 {
        self.dlnk
    }

    /// `N(z)` and `dN/dz` for `0 <= z <= 1`.
    #[inline(always)]
    pub fn eval(&self, z: f64) -> (f64, f64) {
        if z > self.z_lam {
            (self.slope_lam * (1.0 - z), -self.slope_lam)
        } else if z > self.b {
            self.subsonic(z)
        } else {
            (1.0, 0.0)
        }
    }

    /// The adiabatic exponent this law was built for.
    pub fn chi(&self) -> f64 {
        self.chi
    }
}

/// Right-hand side with the quantities the caller may want to inspect.
#[derive(Debug, Clone, Copy)]
pub struct Flows {
    /// Oil flow from H1 to H2, m³/s.
    pub q: f64,
    /// Air mass flow into P1, kg/s.
    pub mdot1: f64,
    /// Air mass flow out of P2, kg/s.
    pub mdot2: f64,
}

/// How the pneumatic chambers stand when a run starts (the `[run] chambers` key and the
/// `# chambers` metadata line).
///
/// By default every run starts from settled chambers: the valve was switched long before
/// the throttle opens. A rig log that begins at the valve switch sees the chambers
/// swing to supply and exhaust against the locked load instead. Those transients are
/// what tells the pneumatic dead volume `v_p0` apart, so the other two starts exist.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Chambers {
    /// Settled for the run's valve position (docs/model.md): the driving chamber at `p_a`,
    /// the other at `p_0`.
    #[default]
    Settled,
    /// Settled for the opposite valve position: the valve switches at `t = 0`, so the
    /// driving chamber fills from `p_0` and the other exhausts from `p_a`.
    Reversed,
    /// Both chambers at `p_0` (the supply was just turned on): the driving chamber fills.
    Exhausted,
}

impl Chambers {
    /// Every start, in the order of the names.
    pub const ALL: [Chambers; 3] = [Chambers::Settled, Chambers::Reversed, Chambers::Exhausted];

    /// The name used in files: `settled`, `reversed`, `exhausted`.
    pub fn name(self) -> &'static str {
        match self {
            Chambers::Settled => "settled",
            Chambers::Reversed => "reversed",
            Chambers::Exhausted => "exhausted",
        }
    }

    /// The start of that name, if any.
    pub fn from_name(s: &str) -> Option<Chambers> {
        Chambers::ALL.into_iter().find(|c| c.name() == s)
    }

    /// Initial `(p_p1, p_p2)` for valve direction `valve`, Pa.
    pub fn pressures(self, r: &Rig, valve: i8) -> (f64, f64) {
        let settled = |v: i8| {
            if v > 0 {
                (r.p_a, r.p_0)
            } else {
                (r.p_0, r.p_a)
            }
        };
        match self {
            Chambers::Settled => settled(valve),
            Chambers::Reversed => settled(-valve),
            Chambers::Exhausted => (r.p_0, r.p_0),
        }
    }
}

impl Model {
    /// Prepares the model of a rig for one valve direction.
    pub fn new(rig: Rig, valve: i8) -> Model {
        let chi = rig.chi;
        let k = (chi / rig.r_gas * (2.0 / (chi + 1.0)).powf((chi + 1.0) / (chi - 1.0))).sqrt();
        let (src1, sink2) = if valve >= 0 {
            (rig.p_a, rig.p_0)
        } else {
            (rig.p_0, rig.p_a)
        };
        Model {
            rig,
            valve: if valve >= 0 { 1 } else { -1 },
            src1,
            sink2,
            c_valve: k * rig.s_np / rig.t_a_k.sqrt(),
            c_throttle: rig.s_nh * (2.0 / rig.rho).sqrt(),
            rt: rig.r_gas * rig.t_a_k,
            inv_m: 1.0 / rig.m_r,
            flow: FlowLaw::new(chi, rig.z_lam),
            air: (rig.air_fraction != 0.0).then(|| EntrainedAir::for_rig(rig.air_fraction, &rig)),
            plain: rig.f_c == 0.0
                && rig.static_friction() == 0.0
                && rig.g_leak == 0.0
                && rig.air_fraction == 0.0
                && rig.supply_droop == 0.0,
        }
    }

    /// The port's opening at spool opening `u` and its slope `d opening/du`: with a spool
    /// overlap `o` (docs/effects.md) the port opens only past it,
    /// `clamp((u − o)/(1 − o), 0, 1)` (`u <= 1` already); without one, `(u, 1)`. The kink
    /// at `u = o` is a segment boundary of every run ([`crate::spool::SpoolPiece::next_contact`]),
    /// so no step straddles it and the slope is that of the step's side.
    #[inline]
    pub fn port(&self, u: f64) -> (f64, f64) {
        self.port_on(u, u > self.rig.spool_overlap)
    }

    /// [`Model::port`] on a given side of the overlap: `open`, the line
    /// `(u − o)/(1 − o)` (continued below `o`), else shut. The sensitivities evaluate
    /// perturbed openings on the nominal step's side, so that a perturbation never
    /// straddles the corner (as a perturbed spool never straddles a contact).
    #[inline]
    pub fn port_on(&self, u: f64, open: bool) -> (f64, f64) {
        let o = self.rig.spool_overlap;
        if o == 0.0 {
            (u, 1.0)
        } else if open {
            (port_line(u, o), 1.0 / (1.0 - o))
        } else {
            (0.0, 0.0)
        }
    }

    /// `∂(port opening)/∂o` at spool opening `u` (see [`Model::port`]): `(u − 1)/(1 − o)²`
    /// where the port is open, 0 where it is shut.
    #[inline]
    fn port_doverlap(&self, u: f64, open: bool) -> f64 {
        let o = self.rig.spool_overlap;
        if open {
            (u - 1.0) / ((1.0 - o) * (1.0 - o))
        } else {
            0.0
        }
    }

    /// The supply's normalised flow `n` towards a fed chamber at pressure `p_c` and its
    /// partial derivatives `(n, ∂n/∂p_c, ∂n/∂p_a, ∂n/∂chi, ∂n/∂z_lam)`: the valve's flow
    /// from `p_a` over its choked flow from `p_a`, `n = N(p_c/p_a)` in [0, 1], and
    /// `n = −(p_c/p_a) N(p_a/p_c)` for the back flow of a chamber above the supply
    /// (the valve law is antisymmetric). See [`Model::supply_at`].
    fn supply_ratio(&self, p_c: f64) -> (f64, f64, f64, f64, f64) {
        let pa = self.rig.p_a;
        if p_c <= pa {
            let z = p_c / pa;
            let (n, dn) = self.flow.eval(z);
            (
                n,
                dn / pa,
                -dn * z / pa,
                self.flow.dn_dchi(z).0,
                self.flow.dn_dzlam(z),
            )
        } else {
            let (w, r) = (pa / p_c, p_c / pa);
            let (n, dn) = self.flow.eval(w);
            (
                -r * n,
                -n / pa + dn / p_c,
                p_c * n / (pa * pa) - dn / pa,
                -r * self.flow.dn_dchi(w).0,
                -r * self.flow.dn_dzlam(w),
            )
        }
    }

    /// The supply pressure at the valve feeding a chamber at `p_c`, and `∂p_s/∂p_c`:
    /// `p_s = p_a − droop n |n|` with `n` the normalised flow of `Model::supply_ratio`.
    /// A supply line whose resistance is turbulent drops a pressure that grows with the
    /// square of the mass flow it carries; `droop` is that drop at choked flow (docs/effects.md,
    /// "Supply droop"). `n` is the flow the valve would pass from the undrooped supply, the
    /// first term in `droop/p_a` of the flow it passes (so `p_s` is explicit, with no
    /// algebraic loop); at no flow the supply is `p_a` exactly, so settled chambers start
    /// as without droop.
    #[inline]
    pub fn supply_at(&self, p_c: f64) -> (f64, f64) {
        let d = self.rig.supply_droop;
        let (n, dn, ..) = self.supply_ratio(p_c);
        (self.rig.p_a - d * n * n.abs(), -2.0 * d * n.abs() * dn)
    }

    /// The fed chamber's [`Fed`] at `x`, from the chamber volumes and the valve flows'
    /// slopes in their outer pressures.
    fn fed(&self, x: &State, vp1: f64, vp2: f64, dm1_da: f64, dm2_db: f64) -> Fed {
        let (row, p_c, coef) = if self.valve > 0 {
            (PP1, x[PP1], self.rig.chi / vp1 * self.rt * dm1_da)
        } else {
            (PP2, x[PP2], -self.rig.chi / vp2 * self.rt * dm2_db)
        };
        let (n, _, dn_pa, dn_chi, dn_zlam) = self.supply_ratio(p_c);
        Fed {
            row,
            coef,
            n,
            dn: (dn_pa, dn_chi, dn_zlam),
        }
    }

    /// The valve's outer pressures at `x`: P1's upstream and its slope in `p_p1`, P2's
    /// downstream and its slope in `p_p2`. The fed chamber's is the drooped supply
    /// ([`Model::supply_at`]), the vented one's `p_0`; without droop they are constants.
    #[inline]
    fn ports(&self, x: &State) -> (f64, f64, f64, f64) {
        self.ports_fed(x, None)
    }

    /// [`Model::ports`] under the drop of the supply a trace logged at the valve
    /// (`Some(drop)`, docs/effects.md): the fed chamber's outer pressure is then
    /// `p_a − drop`, the rig's supply level with the logged droop, with no slope in the
    /// state, and the modelled droop does not act.
    #[inline(always)]
    fn ports_fed(&self, x: &State, supply: Option<f64>) -> (f64, f64, f64, f64) {
        if let Some(drop) = supply {
            let ps = self.rig.p_a - drop;
            if self.valve > 0 {
                (ps, 0.0, self.sink2, 0.0)
            } else {
                (self.src1, 0.0, ps, 0.0)
            }
        } else if self.rig.supply_droop == 0.0 {
            (self.src1, 0.0, self.sink2, 0.0)
        } else if self.valve > 0 {
            let (ps, d) = self.supply_at(x[PP1]);
            (ps, d, self.sink2, 0.0)
        } else {
            let (ps, d) = self.supply_at(x[PP2]);
            (self.src1, 0.0, ps, d)
        }
    }

    /// Friction force opposing the motion at velocity `v` and its slope `dF/dv`: Coulomb
    /// `f_c tanh(v / v_s)`, or with a breakaway force `f_s` different from `f_c` the
    /// Stribeck curve of docs/effects.md, `(f_c + (f_s - f_c) exp(-(v/v_st)^2)) tanh(v / v_s)`.
    /// The tanh regularises the sign at rest, so the curve rises to about `f_s` within a
    /// few `v_s` and falls to `f_c` beyond a few `v_st`.
    #[inline]
    pub fn friction(&self, v: f64) -> (f64, f64) {
        let r = &self.rig;
        let f_s = r.static_friction();
        if r.f_c == 0.0 && f_s == 0.0 {
            return (0.0, 0.0);
        }
        let th = (v / r.v_s).tanh();
        if f_s == r.f_c {
            // Written as before the Stribeck term existed, so Coulomb runs keep their bits.
            return (r.f_c * th, r.f_c / r.v_s * (1.0 - th * th));
        }
        let dth = (1.0 - th * th) / r.v_s;
        let w = v / r.v_st;
        let g = (-w * w).exp();
        let level = r.f_c + (f_s - r.f_c) * g;
        let dlevel = (f_s - r.f_c) * g * (-2.0 * w / r.v_st);
        (level * th, dlevel * th + level * dth)
    }

    /// Oil flow from H1 to H2 (throttle and laminar leakage `g_leak dp`, docs/effects.md) at
    /// opening `u`, its derivative with respect to `dp` and its throttle part per unit
    /// opening.
    #[inline]
    pub fn oil_flow(&self, u: f64, dp: f64) -> (f64, f64, f64) {
        let (q, dq, q_u) = self.throttle_flow(u, dp);
        let g = self.rig.g_leak;
        if g == 0.0 {
            (q, dq, q_u)
        } else {
            (q + g * dp, dq + g, q_u)
        }
    }

    /// The same model with free air entrained in the oil (see [`EntrainedAir`]): the
    /// hydraulic chambers use `E(p_h1)` and `E(p_h2)` instead of the constant `e_oil`.
    /// A fraction of 0 gives back the constant-modulus model exactly.
    pub fn with_air(mut self, air: EntrainedAir) -> Model {
        self.air = (air.fraction != 0.0).then_some(air);
        self.plain = self.plain && self.air.is_none();
        self
    }

    /// The entrained air, if any.
    pub fn air(&self) -> Option<EntrainedAir> {
        self.air
    }

    /// Effective bulk modulus of the oil at pressure `p` and its derivative `dE/dp`:
    /// `(e_oil, 0)` without entrained air.
    #[inline]
    pub fn modulus(&self, p: f64) -> (f64, f64) {
        match &self.air {
            None => (self.rig.e_oil, 0.0),
            Some(a) => a.modulus(self.rig.e_oil, p),
        }
    }

    /// Mass flow from `a` to `b` through the valve (antisymmetric) and its partial
    /// derivatives with respect to `a` and `b`.
    #[inline(always)]
    pub fn valve_flow(&self, a: f64, b: f64) -> (f64, f64, f64) {
        let c = self.c_valve;
        if a >= b {
            let z = b / a;
            let (n, dn) = self.flow.eval(z);
            (c * a * n, c * (n - z * dn), c * dn)
        } else {
            let z = a / b;
            let (n, dn) = self.flow.eval(z);
            (-c * b * n, -c * dn, -c * (n - z * dn))
        }
    }

    /// `∂m/∂chi` of [`Model::valve_flow`] from `a` to `b`: through the flow function
    /// ([`FlowLaw::dn_dchi`]) and the flow coefficient `K(chi)` of `c_valve`
    /// ([`FlowLaw::dlnk_dchi`]).
    pub fn valve_flow_dchi(&self, a: f64, b: f64) -> f64 {
        let (signed_up, z) = Self::upstream(a, b);
        let (dn_chi, n) = self.flow.dn_dchi(z);
        self.c_valve * signed_up * (dn_chi + n * self.flow.dlnk_dchi())
    }

    /// `∂m/∂z_lam` of [`Model::valve_flow`] from `a` to `b` ([`FlowLaw::dn_dzlam`]).
    pub fn valve_flow_dzlam(&self, a: f64, b: f64) -> f64 {
        let (signed_up, z) = Self::upstream(a, b);
        self.c_valve * signed_up * self.flow.dn_dzlam(z)
    }

    /// The valve flow's upstream pressure, signed as the flow (`+a` from `a` to `b`,
    /// `−b` back), and its pressure ratio `z <= 1`: the branch [`Model::valve_flow`]
    /// takes, for its parameter derivatives.
    fn upstream(a: f64, b: f64) -> (f64, f64) {
        if a >= b {
            (a, b / a)
        } else {
            (-b, a / b)
        }
    }

    /// Oil flow through the throttle from H1 to H2 at opening `u`, its derivative with
    /// respect to the pressure drop and its value per unit opening.
    #[inline]
    pub fn throttle_flow(&self, u: f64, dp: f64) -> (f64, f64, f64) {
        let dl2 = self.rig.dp_lam * self.rig.dp_lam;
        let s = dp * dp + dl2;
        let s_m14 = s.sqrt().sqrt().recip();
        let per_u = self.c_throttle * dp * s_m14;
        let dq = self.c_throttle * u * s_m14 / s * (0.5 * dp * dp + dl2);
        (u * per_u, dq, per_u)
    }

    /// Chamber volumes `(V_H1, V_H2, V_P1, V_P2)` at position `y`.
    #[inline]
    pub fn volumes(&self, y: f64) -> (f64, f64, f64, f64) {
        let r = &self.rig;
        (
            r.v_h0 + (r.stroke - y) * r.s_h,
            r.v_h0 + y * r.s_h,
            r.v_p0 + y * r.s_p,
            r.v_p0 + (r.stroke - y) * r.s_p,
        )
    }

    /// `(1/V_H1, 1/V_H2, 1/V_P1, 1/V_P2)` from one division (three ulp at most each).
    #[inline]
    fn inverse_volumes(vh1: f64, vh2: f64, vp1: f64, vp2: f64) -> (f64, f64, f64, f64) {
        let (h, p) = (vh1 * vh2, vp1 * vp2);
        let inv = 1.0 / (h * p);
        let (ih, ip) = (p * inv, h * inv);
        (vh2 * ih, vh1 * ih, vp2 * ip, vp1 * ip)
    }

    /// Net force on the assembly without the velocity-dependent terms.
    #[inline]
    pub fn static_force(&self, x: &State) -> f64 {
        let r = &self.rig;
        (x[PP1] - x[PP2]) * r.s_p - (x[PH1] - x[PH2]) * r.s_h - r.f_r
    }

    /// Flows at state `x` and opening `u`.
    pub fn flows(&self, u: f64, x: &State) -> Flows {
        let (m1, m2) = self.air_flows(x);
        Flows {
            q: self.oil_flow(self.port(u).0, x[PH1] - x[PH2]).0,
            mdot1: m1,
            mdot2: m2,
        }
    }

    /// `dx/dt` at opening `u`.
    ///
    /// Two copies of one body (`Model::rhs_with`): the base model's skips the tests for
    /// friction, leakage and entrained air, whose branches and the register spills around
    /// their calls were a sixth of the right-hand side's instructions on the reference
    /// scenarios. Both compute the same expressions, so the same bits: without those
    /// effects the general body's friction is `0` (`f - 0 = f` exactly), its oil flow the
    /// throttle's and its modulus `e_oil`.
    #[inline]
    pub fn rhs(&self, u: f64, motion: Motion, x: &State) -> State {
        let u = self.port(u).0;
        if self.plain {
            self.rhs_with::<true>(u, None, motion, x)
        } else {
            self.rhs_with::<false>(u, None, motion, x)
        }
    }

    /// [`Model::rhs`] with the drop of the supply a trace logged at the valve at this
    /// instant (`None`: the rig's supply, drooped or not): a replay of such a trace feeds
    /// the chamber from `p_a − drop`.
    #[inline]
    pub fn rhs_supplied(&self, u: f64, supply: Option<f64>, motion: Motion, x: &State) -> State {
        match supply {
            None => self.rhs(u, motion, x),
            Some(_) => self.rhs_with::<false>(self.port(u).0, supply, motion, x),
        }
    }

    /// The body of [`Model::rhs`]; `PLAIN` says the model has no friction, leakage or
    /// entrained air (`self.plain`) and no logged supply.
    #[inline(always)]
    fn rhs_with<const PLAIN: bool>(
        &self,
        u: f64,
        supply: Option<f64>,
        motion: Motion,
        x: &State,
    ) -> State {
        let r = &self.rig;
        let (y, v) = (x[Y], x[V]);
        let (vh1, vh2, vp1, vp2) = self.volumes(y);
        let q = if PLAIN {
            self.throttle_flow(u, x[PH1] - x[PH2]).0
        } else {
            self.oil_flow(u, x[PH1] - x[PH2]).0
        };
        let (up1, down2) = if PLAIN {
            (self.src1, self.sink2)
        } else {
            let (a, _, b, _) = self.ports_fed(x, supply);
            (a, b)
        };
        let m1 = self.valve_flow(up1, x[PP1]).0;
        let m2 = self.valve_flow(x[PP2], down2).0;
        let (dy, dv) = match motion {
            Motion::Free => {
                let f = if PLAIN {
                    self.static_force(x) - r.c_eta * v
                } else {
                    self.static_force(x) - r.c_eta * v - self.friction(v).0
                };
                (v, f * self.inv_m)
            }
            _ => (0.0, 0.0),
        };
        // Multiplications by reciprocals where there were six divisions (a division costs
        // four to five times a multiplication's throughput).
        let (ivh1, ivh2, ivp1, ivp2) = Self::inverse_volumes(vh1, vh2, vp1, vp2);
        let sv = r.s_h * v;
        let (e1, e2) = if PLAIN {
            (r.e_oil, r.e_oil)
        } else {
            (self.modulus(x[PH1]).0, self.modulus(x[PH2]).0)
        };
        State::new(
            dy,
            dv,
            e1 * ivh1 * (sv - q),
            e2 * ivh2 * (q - sv),
            r.chi * ivp1 * (m1 * self.rt - x[PP1] * r.s_p * v),
            r.chi * ivp2 * (x[PP2] * r.s_p * v - m2 * self.rt),
        )
    }

    /// Analytic Jacobian `∂f/∂x` and `∂f/∂u` at opening `u`.
    #[inline]
    pub fn jacobian(&self, u: f64, motion: Motion, x: &State) -> (Jac, State) {
        self.jacobian_on(u, u > self.rig.spool_overlap, motion, x)
    }

    /// [`Model::jacobian`] with the port on a given side of the overlap
    /// ([`Model::port_on`]).
    #[inline]
    pub fn jacobian_on(&self, u: f64, open: bool, motion: Motion, x: &State) -> (Jac, State) {
        let (j, f_u, _) = self.jacobian_supplied(u, open, None, motion, x);
        (j, f_u)
    }

    /// [`Model::jacobian_on`] under a logged supply drop `supply` ([`Model::rhs_supplied`]),
    /// with `∂f/∂p_s` as a third part (zero without one): the replay's time derivative
    /// gains `−∂f/∂p_s · d(drop)/dt` where the logged supply changes.
    #[inline]
    pub fn jacobian_supplied(
        &self,
        u: f64,
        open: bool,
        supply: Option<f64>,
        motion: Motion,
        x: &State,
    ) -> (Jac, State, State) {
        let r = &self.rig;
        let (y, v) = (x[Y], x[V]);
        let (vh1, vh2, vp1, vp2) = self.volumes(y);
        let (u, du_port) = self.port_on(u, open);
        let (q, dq, q_u) = self.oil_flow(u, x[PH1] - x[PH2]);
        let (up1, dup1, down2, ddown2) = self.ports_fed(x, supply);
        let (m1, dm1_da, mut dm1_dp1) = self.valve_flow(up1, x[PP1]);
        let (m2, mut dm2_dp2, dm2_db) = self.valve_flow(x[PP2], down2);
        // A drooping supply moves with the fed chamber's pressure.
        if dup1 != 0.0 {
            dm1_dp1 += dm1_da * dup1;
        }
        if ddown2 != 0.0 {
            dm2_dp2 += dm2_db * ddown2;
        }
        let mut j = Jac::zeros();
        let im = self.inv_m;
        if motion == Motion::Free {
            j[(Y, V)] = 1.0;
            j[(V, V)] = (-r.c_eta - self.friction(v).1) * im;
            j[(V, PH1)] = -r.s_h * im;
            j[(V, PH2)] = r.s_h * im;
            j[(V, PP1)] = r.s_p * im;
            j[(V, PP2)] = -r.s_p * im;
        }
        let (ivh1, ivh2, ivp1, ivp2) = Self::inverse_volumes(vh1, vh2, vp1, vp2);
        let sv = r.s_h * v;
        let (e1, de1) = self.modulus(x[PH1]);
        let (e2, de2) = self.modulus(x[PH2]);
        let (a1, a2) = (e1 * ivh1, e2 * ivh2);
        let f2 = a1 * (sv - q);
        let f3 = a2 * (q - sv);
        j[(PH1, Y)] = f2 * r.s_h * ivh1;
        j[(PH1, V)] = a1 * r.s_h;
        j[(PH1, PH1)] = -a1 * dq + de1 * ivh1 * (sv - q);
        j[(PH1, PH2)] = a1 * dq;
        j[(PH2, Y)] = -f3 * r.s_h * ivh2;
        j[(PH2, V)] = -a2 * r.s_h;
        j[(PH2, PH1)] = a2 * dq;
        j[(PH2, PH2)] = -a2 * dq + de2 * ivh2 * (q - sv);
        let (c1, c2) = (r.chi * ivp1, r.chi * ivp2);
        let f4 = c1 * (m1 * self.rt - x[PP1] * r.s_p * v);
        let f5 = c2 * (x[PP2] * r.s_p * v - m2 * self.rt);
        j[(PP1, Y)] = -f4 * r.s_p * ivp1;
        j[(PP1, V)] = -c1 * x[PP1] * r.s_p;
        j[(PP1, PP1)] = c1 * (self.rt * dm1_dp1 - r.s_p * v);
        j[(PP2, Y)] = f5 * r.s_p * ivp2;
        j[(PP2, V)] = c2 * x[PP2] * r.s_p;
        j[(PP2, PP2)] = c2 * (r.s_p * v - self.rt * dm2_dp2);
        if motion != Motion::Free {
            // Held against a stop: y and v are frozen, so nothing depends on them.
            for i in 0..6 {
                j[(i, Y)] = 0.0;
                j[(i, V)] = 0.0;
            }
        }
        let mut f_u = State::zeros();
        f_u[PH1] = -a1 * q_u * du_port;
        f_u[PH2] = a2 * q_u * du_port;
        let mut f_ps = State::zeros();
        if supply.is_some() {
            if self.valve > 0 {
                f_ps[PP1] = c1 * self.rt * dm1_da;
            } else {
                f_ps[PP2] = -c2 * self.rt * dm2_db;
            }
        }
        (j, f_u, f_ps)
    }

    /// `j x` for a matrix with the sparsity of [`Model::jacobian`] ([`JAC_PATTERN`]): the
    /// sensitivities multiply twelve vectors per column and step by stage Jacobians and
    /// their derivatives, and 16 of the 36 entries are structurally zero. The sums run in
    /// nalgebra's order (column by column), so the result is the dense product's bit for
    /// bit, up to the sign of an exact zero.
    #[inline]
    pub fn jac_mul(j: &Jac, x: &State) -> State {
        debug_assert!((0..6).all(|r| (0..6).all(|c| JAC_PATTERN[r][c] || j[(r, c)] == 0.0)));
        State::new(
            j[(Y, V)] * x[V],
            j[(V, V)] * x[V]
                + j[(V, PH1)] * x[PH1]
                + j[(V, PH2)] * x[PH2]
                + j[(V, PP1)] * x[PP1]
                + j[(V, PP2)] * x[PP2],
            j[(PH1, Y)] * x[Y]
                + j[(PH1, V)] * x[V]
                + j[(PH1, PH1)] * x[PH1]
                + j[(PH1, PH2)] * x[PH2],
            j[(PH2, Y)] * x[Y]
                + j[(PH2, V)] * x[V]
                + j[(PH2, PH1)] * x[PH1]
                + j[(PH2, PH2)] * x[PH2],
            j[(PP1, Y)] * x[Y] + j[(PP1, V)] * x[V] + j[(PP1, PP1)] * x[PP1],
            j[(PP2, Y)] * x[Y] + j[(PP2, V)] * x[V] + j[(PP2, PP2)] * x[PP2],
        )
    }

    /// `∂f/∂p` at opening `u` and fixed state `x` for the rig parameter `name`, in natural
    /// units (per N, per m³, ...): the parameter columns of the forward sensitivity
    /// equations, next to the state Jacobian [`Model::jacobian`].
    ///
    /// `Some(0)` for the parameters that do not enter `f` at fixed `x` and `u`: `p_hc`
    /// (only the initial balance), `spool_tau`, `spool_wn`, `spool_zeta` (only the opening
    /// `u(t)`) and `sensor_delay` (only the sampling); their sensitivities enter through the
    /// initial state, the input and the sample times instead. `chi` and `z_lam` reshape the
    /// valve's flow function ([`FlowLaw::dn_dchi`]). `None` for unknown names.
    /// `f_s` while it follows `f_c` is differentiated as
    /// the breakaway force set apart from `f_c` (what changing it does).
    pub fn rhs_param_derivative(
        &self,
        name: &str,
        u: f64,
        motion: Motion,
        x: &State,
    ) -> Option<State> {
        self.param_pieces(u, motion, x).derivative(name)
    }

    /// The pieces of `f` that [`Model::rhs_param_derivative`] needs at `(u, x)`, evaluated
    /// once: the forward sensitivities take every parameter column at the same stage, so
    /// the flows, moduli and `f` itself are shared by all of them
    /// ([`ParamPieces::derivative`] is then a few multiplications per column).
    pub fn param_pieces(&self, u: f64, motion: Motion, x: &State) -> ParamPieces<'_> {
        self.param_pieces_with(u, motion, x, self.rhs(u, motion, x))
    }

    /// [`Model::param_pieces`] with `f = rhs(u, motion, x)` already at hand (a Rodas4
    /// stage has evaluated it: [`crate::integrator::Stages::f`]).
    #[inline]
    pub fn param_pieces_with(
        &self,
        u: f64,
        motion: Motion,
        x: &State,
        f: State,
    ) -> ParamPieces<'_> {
        self.param_pieces_on(u, u > self.rig.spool_overlap, motion, x, f)
    }

    /// [`Model::param_pieces_with`] with the port on a given side of the overlap
    /// ([`Model::port_on`]): the sensitivities take a step's stages on the step's side.
    #[inline]
    pub fn param_pieces_on(
        &self,
        u: f64,
        open: bool,
        motion: Motion,
        x: &State,
        f: State,
    ) -> ParamPieces<'_> {
        self.param_pieces_supplied(u, open, None, motion, x, f)
    }

    /// [`Model::param_pieces_on`] under a logged supply drop ([`Model::rhs_supplied`]):
    /// the fed port is `p_a − drop`, so `p_a` acts on it as without droop, and
    /// `supply_droop` not at all.
    #[inline]
    pub fn param_pieces_supplied(
        &self,
        u: f64,
        open: bool,
        supply: Option<f64>,
        motion: Motion,
        x: &State,
        f: State,
    ) -> ParamPieces<'_> {
        let (vh1, vh2, vp1, vp2) = self.volumes(x[Y]);
        let dp = x[PH1] - x[PH2];
        let u_spool = u;
        let u = self.port_on(u, open).0;
        let (q, _, per_u) = self.oil_flow(u, dp);
        let (up1, _, down2, _) = self.ports_fed(x, supply);
        let (m1, dm1_da, _) = self.valve_flow(up1, x[PP1]);
        let (m2, _, dm2_db) = self.valve_flow(x[PP2], down2);
        let (e1, _) = self.modulus(x[PH1]);
        let (e2, _) = self.modulus(x[PH2]);
        let fed = (self.rig.supply_droop != 0.0 && supply.is_none())
            .then(|| self.fed(x, vp1, vp2, dm1_da, dm2_db));
        ParamPieces {
            model: self,
            logged: supply.is_some(),
            u,
            u_spool,
            open,
            per_u,
            ports: (up1, down2),
            fed,
            x: *x,
            free: motion == Motion::Free,
            vols: (vh1, vh2, vp1, vp2),
            dp,
            q,
            q_thr: u * per_u,
            m: (m1, dm1_da, m2, dm2_db),
            e: (e1, e2),
            f,
            air: self.air.unwrap_or(EntrainedAir::for_rig(0.0, &self.rig)),
            kappa: self.air.map(|a| {
                (
                    air_kappa(&a, self.rig.e_oil, x[PH1]),
                    air_kappa(&a, self.rig.e_oil, x[PH2]),
                )
            }),
        }
    }

    /// Initial state (docs/model.md): valve switched, throttle closed, chambers settled.
    pub fn initial_state(&self, y0: f64) -> State {
        self.initial_state_with(y0, Chambers::Settled)
    }

    /// Initial state with the pneumatic chambers as `chambers` says, the load at rest at
    /// `y0` and the hydraulic pressures in static balance with those chamber pressures
    /// around the precharge `p_hc` (the throttle has been shut long enough for the oil
    /// to settle). [`Chambers::Settled`] is the default start.
    pub fn initial_state_with(&self, y0: f64, chambers: Chambers) -> State {
        let r = &self.rig;
        let (pp1, pp2) = chambers.pressures(r, self.valve);
        let (vh1, vh2, _, _) = self.volumes(y0);
        let d = ((pp1 - pp2) * r.s_p - r.f_r) / r.s_h;
        let ph1 = r.p_hc + d * vh2 / (vh1 + vh2);
        let ph2 = r.p_hc - d * vh1 / (vh1 + vh2);
        State::new(y0, 0.0, ph1, ph2, pp1, pp2)
    }

    /// Stiffness of the locked oil column at the oil modulus, `E S_H² (1/V_H1 + 1/V_H2)`,
    /// N/m (entrained air, if any, is not included: its modulus depends on the pressures).
    pub fn oil_stiffness(&self, y: f64) -> f64 {
        let (vh1, vh2, _, _) = self.volumes(y);
        self.rig.e_oil * self.rig.s_h * self.rig.s_h * (1.0 / vh1 + 1.0 / vh2)
    }

    /// Oil held in each hydraulic chamber, referred to the precharge pressure:
    /// `(V_H1 exp((p_h1 - p_hc)/E), V_H2 exp((p_h2 - p_hc)/E))`, m³.
    ///
    /// A fixed amount of oil obeys `dp = -E(p) dV/V`, so `V exp(integral of dp/E)` from
    /// `p_hc` is constant while the throttle is shut (`q = 0`); with flow, oil moves from
    /// one to the other. With entrained air the integral gains the bubbles' term (see
    /// [`EntrainedAir::compliance_integral`]). Used by the conservation tests of the
    /// locked load.
    pub fn oil_content(&self, x: &State) -> (f64, f64) {
        let (vh1, vh2, _, _) = self.volumes(x[Y]);
        let e = self.rig.e_oil;
        let p = self.rig.p_hc;
        let air = |ph: f64| self.air.map_or(0.0, |a| a.compliance_integral(p, ph));
        (
            vh1 * ((x[PH1] - p) / e + air(x[PH1])).exp(),
            vh2 * ((x[PH2] - p) / e + air(x[PH2])).exp(),
        )
    }

    /// Air mass flows `(into P1, out of P2)` at state `x`, kg/s.
    ///
    /// The chambers are adiabatic with inflow at `T_a`, so the equations fix
    /// `d(p V)/dt = chi R T_a mdot - (chi - 1) p dV/dt` for each chamber; the mass balance
    /// test integrates the flows along a run and checks the pressures against it.
    pub fn air_flows(&self, x: &State) -> (f64, f64) {
        let (up1, _, down2, _) = self.ports(x);
        (
            self.valve_flow(up1, x[PP1]).0,
            self.valve_flow(x[PP2], down2).0,
        )
    }

    /// `R T_a`, J/kg.
    pub fn rt(&self) -> f64 {
        self.rt
    }
}

/// The port's opening at spool opening `u` (in [0, 1]) for a spool overlap `o`
/// (docs/effects.md): `clamp((u − o)/(1 − o), 0, 1)`, `u` itself without an overlap. The
/// one opening law: [`Model::port`] is it (with its slope), and whatever shows the opening
/// the oil sees (the design's plot) takes it from here.
#[inline]
pub fn port_opening(u: f64, o: f64) -> f64 {
    if o == 0.0 {
        u
    } else if u > o {
        port_line(u, o)
    } else {
        0.0
    }
}

/// The open side of [`port_opening`], `(u − o)/(1 − o)` (continued below `o`).
#[inline(always)]
fn port_line(u: f64, o: f64) -> f64 {
    (u - o) / (1.0 - o)
}

/// The factorisation of the Rosenbrock iteration matrix `W = ig I - J` for the structure
/// of [`Model::jacobian`], solved six times per step (one solve per stage).
///
/// **Structure.** In the order `(y, v, p_h1, p_h2, p_p1, p_p2)` the Jacobian is zero
/// outside this pattern (x: may be nonzero):
///
/// ```text
///          y  v  h1 h2 p1 p2
///   y    [ .  x  .  .  .  . ]      the pressures see each other only through the
///   v    [ .  x  x  x  x  x ]      throttle (h1 <-> h2); they see the mechanics (y, v)
///   h1   [ x  x  x  x  .  . ]      through the volumes and the piston, and the
///   h2   [ x  x  x  x  .  . ]      mechanics see them through the force (row v).
///   p1   [ x  x  .  .  x  . ]
///   p2   [ x  x  .  .  .  x ]
/// ```
///
/// So `W` is an arrow: a block-diagonal pressure part `A = diag(W_p1, W_p2, W_h)` (`W_h`
/// the 2×2 hydraulic block) bordered by the two mechanical states. Eliminating the
/// pressures first creates no fill-in outside the border: `W x = b` is
/// `x_m = S^-1 (b_m - W_mp A^-1 b_p)` and `x_p = A^-1 b_p - G x_m` with `G = A^-1 W_pm`
/// and the 2×2 Schur complement `S = W_mm - W_mp G`. A solve costs 40 flops with short
/// dependency chains instead of the dense LU's 66 through a permutation, and the
/// factorisation about 40 flops and 5 divisions instead of about 125 and 6 with a pivot
/// search and row swaps.
///
/// **Why no pivot search.** Gaussian elimination without pivoting is backward stable on
/// a matrix diagonally dominant by rows (growth factor at most 2, Higham, *Accuracy and
/// Stability of Numerical Algorithms*, §9.5), and the pressure block is such a matrix:
/// each chamber's diagonal is `ig` plus what the valve or the throttle does to that
/// chamber's own pressure, which is dissipative (a higher pressure drives less air in
/// and more oil out: `-dmdot1/dp_p1 >= 0`, `dq/d(p_h1 - p_h2) >= 0`), and the one
/// off-diagonal coupling, the throttle's `h1 <-> h2`, is the same throttle term. What is
/// not dissipative is the compression of a shrinking chamber (`chi s_P |v| / V_P`) and the
/// entrained air's `dE/dp` term; they only eat into the margin `ig`. The factorisation
/// therefore checks, for each pressure row, `|W_ii| - |W_ij| >= ig / 2` over its block
/// ([`RigLu::DOMINANCE`]), and in the Schur complement — where the pressures' springs add
/// to the mechanical diagonal with one sign — that the determinant did not cancel to below
/// [`RigLu::CANCELLATION`] of its terms; it is solved by Cramer's rule, which is forward
/// stable for 2×2 systems (Higham §1.10.1). The pattern itself is checked too (any other
/// nonzero entry, from a future term of the model, must not be dropped silently). If any
/// check fails — a very long step on a fast-shrinking chamber, a matrix that is not
/// finite — the step uses the dense LU with partial pivoting ([`Lu`]) instead. Every step
/// of S1, S2 run to 60 s, a valve switch and S2 with entrained air passes the checks
/// (test `every_step_of_the_reference_scenarios_takes_the_structured_factorisation`), and
/// the tests compare both factorisations' backward errors at every sample state over ten
/// decades of step sizes: the structured one is never worse, and with steps up to 1 ms
/// it is exact to eps in the states' natural scales where the pivoting LU, which picks
/// its pivots by magnitudes in mixed units (Pa against m/s), loses six or more digits.
#[derive(Debug, Clone, Copy)]
pub enum RigLu {
    /// The structured factorisation.
    Arrow(Arrow),
    /// The fallback.
    Dense(Lu<6>),
}

/// The factors of [`RigLu::Arrow`].
#[derive(Debug, Clone, Copy)]
pub struct Arrow {
    /// `1 / W_p1`, `1 / W_p2`.
    r4: f64,
    r5: f64,
    /// The hydraulic block's LU: `1 / W_h1h1`, `W_h2h1 / W_h1h1`, `W_h1h2`, `1 / U_h2h2`.
    r2: f64,
    l32: f64,
    w23: f64,
    r3: f64,
    /// Row v of `W` over the pressures (`W_mp`; row y is zero there).
    wv: [f64; 4],
    /// `G = A^-1 W_pm`, rows `h1, h2, p1, p2`, columns `y, v`.
    g: [[f64; 2]; 4],
    /// The Schur complement `S` and `1 / det S`.
    s: [[f64; 2]; 2],
    rdet: f64,
}

impl RigLu {
    /// Each pressure row must be diagonally dominant within its block by at least this
    /// fraction of `ig = 1 / (gamma h)` for the factorisation to skip the pivot search.
    pub const DOMINANCE: f64 = 0.5;
    /// The Schur complement's determinant must keep at least this fraction of the sum of
    /// its two products' magnitudes (it lost at most six digits to cancellation).
    pub const CANCELLATION: f64 = 1e-6;

    /// Whether the structured factorisation was used (for the tests and the benchmarks).
    pub fn is_structured(&self) -> bool {
        matches!(self, RigLu::Arrow(_))
    }

    /// The structured factorisation, or `None` if a check of [`RigLu`]'s doc fails.
    /// Built in place as the enum (an `Arrow` wrapped afterwards was one more copy).
    #[inline]
    fn arrow(j: &Jac, ig: f64) -> Option<RigLu> {
        // Every structural zero of the pattern, from the pattern itself (a hand-kept
        // list once missed `(p_p2, p_p1)`).
        const ZERO: [(usize, usize); 16] = structural_zeros(&JAC_PATTERN);
        if ZERO.iter().any(|&(i, k)| j[(i, k)] != 0.0) || !(ig > 0.0 && ig.is_finite()) {
            return None;
        }
        let margin = Self::DOMINANCE * ig;
        let w22 = ig - j[(PH1, PH1)];
        let w23 = -j[(PH1, PH2)];
        let w32 = -j[(PH2, PH1)];
        let w33 = ig - j[(PH2, PH2)];
        let w44 = ig - j[(PP1, PP1)];
        let w55 = ig - j[(PP2, PP2)];
        if !(w22 - w23.abs() >= margin
            && w33 - w32.abs() >= margin
            && w44 >= margin
            && w55 >= margin)
        {
            return None;
        }
        let r2 = 1.0 / w22;
        let l32 = w32 * r2;
        let r3 = 1.0 / (w33 - l32 * w23);
        let r4 = 1.0 / w44;
        let r5 = 1.0 / w55;
        let wv = [-j[(V, PH1)], -j[(V, PH2)], -j[(V, PP1)], -j[(V, PP2)]];
        let mut g = [[0.0; 2]; 4];
        let mut s = [[ig - j[(Y, Y)], -j[(Y, V)]], [0.0, ig - j[(V, V)]]];
        for c in 0..2 {
            let m = [Y, V][c];
            let (b2, b3) = (-j[(PH1, m)], -j[(PH2, m)]);
            let y3 = (b3 - l32 * b2) * r3;
            let y2 = (b2 - w23 * y3) * r2;
            g[0][c] = y2;
            g[1][c] = y3;
            g[2][c] = -j[(PP1, m)] * r4;
            g[3][c] = -j[(PP2, m)] * r5;
            s[1][c] -= wv[0] * g[0][c] + wv[1] * g[1][c] + wv[2] * g[2][c] + wv[3] * g[3][c];
        }
        let (p, q) = (s[0][0] * s[1][1], s[0][1] * s[1][0]);
        let det = p - q;
        if !(det.is_finite() && det.abs() >= Self::CANCELLATION * (p.abs() + q.abs())) || det == 0.0
        {
            return None;
        }
        Some(RigLu::Arrow(Arrow {
            r4,
            r5,
            r2,
            l32,
            w23,
            r3,
            wv,
            g,
            s,
            rdet: 1.0 / det,
        }))
    }

    /// `W^-1 b`. Always inlined into the step's six stages (the call with its vectors
    /// through memory was a quarter of a solve's instructions); the fallback's solve stays
    /// out of line.
    #[inline(always)]
    pub fn solve(&self, b: State) -> State {
        let a = match self {
            RigLu::Arrow(a) => a,
            RigLu::Dense(lu) => return Self::dense_solve(lu, b),
        };
        // A^-1 b_p: the two pneumatic chambers, then the hydraulic block.
        let y4 = b[PP1] * a.r4;
        let y5 = b[PP2] * a.r5;
        let y3 = (b[PH2] - a.l32 * b[PH1]) * a.r3;
        let y2 = (b[PH1] - a.w23 * y3) * a.r2;
        // The mechanics: S x_m = b_m - W_mp A^-1 b_p, by Cramer's rule.
        let c0 = b[Y];
        let c1 = b[V] - (a.wv[0] * y2 + a.wv[1] * y3 + a.wv[2] * y4 + a.wv[3] * y5);
        let x0 = (a.s[1][1] * c0 - a.s[0][1] * c1) * a.rdet;
        let x1 = (a.s[0][0] * c1 - a.s[1][0] * c0) * a.rdet;
        // Back to the pressures: x_p = A^-1 b_p - G x_m.
        let g = &a.g;
        State::new(
            x0,
            x1,
            y2 - (g[0][0] * x0 + g[0][1] * x1),
            y3 - (g[1][0] * x0 + g[1][1] * x1),
            y4 - (g[2][0] * x0 + g[2][1] * x1),
            y5 - (g[3][0] * x0 + g[3][1] * x1),
        )
    }
}

impl RigLu {
    /// The fallback's solve, out of line (see [`RigLu::solve`]).
    #[inline(never)]
    fn dense_solve(lu: &Lu<6>, b: State) -> State {
        lu.solve(b)
    }
}

impl Factor<6> for RigLu {
    #[inline]
    fn factor(j: &Jac, ig: f64) -> Option<RigLu> {
        RigLu::arrow(j, ig).or_else(|| <Lu<6> as Factor<6>>::factor(j, ig).map(RigLu::Dense))
    }
    #[inline(always)]
    fn solve(&self, b: State) -> State {
        RigLu::solve(self, b)
    }
}

/// The `(row, column)` entries `pattern` marks as zero, row by row (`N` of them).
const fn structural_zeros<const N: usize>(pattern: &[[bool; 6]; 6]) -> [(usize, usize); N] {
    let mut out = [(0, 0); N];
    let (mut n, mut r) = (0, 0);
    while r < 6 {
        let mut c = 0;
        while c < 6 {
            if !pattern[r][c] {
                out[n] = (r, c);
                n += 1;
            }
            c += 1;
        }
        r += 1;
    }
    assert!(n == N, "the count of structural zeros");
    out
}

/// Where [`Model::jacobian`] can be nonzero (`JAC_PATTERN[row][column]`, rows and columns
/// `y, v, p_h1, p_h2, p_p1, p_p2`): the position moves with the velocity; the velocity
/// with itself (damping, friction) and the four pressures (forces); each hydraulic
/// pressure with the position and velocity (its chamber's volume) and both hydraulic
/// pressures (the throttle, the modulus); each pneumatic pressure with the position,
/// the velocity and itself (its valve). [`Model::jac_mul`] multiplies by this pattern
/// only; test `the_jacobian_has_the_pattern_jac_mul_assumes` holds the model to it.
pub const JAC_PATTERN: [[bool; 6]; 6] = [
    [false, true, false, false, false, false],
    [false, true, true, true, true, true],
    [true, true, true, true, false, false],
    [true, true, true, true, false, false],
    [true, true, false, false, true, false],
    [true, true, false, false, false, true],
];

/// The shared pieces of `f` at one `(u, x)` ([`Model::param_pieces`]).
#[derive(Debug, Clone, Copy)]
pub struct ParamPieces<'a> {
    model: &'a Model,
    /// Whether the fed port is a logged supply ([`Model::param_pieces_supplied`]).
    logged: bool,
    /// The port's opening ([`Model::port`]).
    u: f64,
    /// The spool's opening it comes from.
    u_spool: f64,
    /// The side of the overlap the port is taken on ([`Model::port_on`]).
    open: bool,
    /// The throttle's flow per unit port opening.
    per_u: f64,
    /// The valve's outer pressures (P1's upstream, P2's downstream).
    ports: (f64, f64),
    /// The chamber the drooping supply feeds, where the supply droops.
    fed: Option<Fed>,
    x: State,
    free: bool,
    /// `(V_h1, V_h2, V_p1, V_p2)`.
    vols: (f64, f64, f64, f64),
    dp: f64,
    q: f64,
    q_thr: f64,
    /// `(m_1, ∂m_1/∂a, m_2, ∂m_2/∂b)` of the two valve flows.
    m: (f64, f64, f64, f64),
    /// Effective moduli of the two hydraulic chambers.
    e: (f64, f64),
    f: State,
    /// The entrained air (a fraction of 0 where the model has none).
    air: EntrainedAir,
    /// `κ` of the air at the two hydraulic pressures, where the model has air.
    kappa: Option<(f64, f64)>,
}

/// The chamber a drooping supply feeds ([`Model::supply_at`]): its row of `f`, the
/// coefficient `∂f_row/∂p_s`, and the normalised flow `n` with its partial derivatives by
/// `p_a`, `chi` and `z_lam`, so a parameter's `∂f/∂p` gains `coef ∂p_s/∂p`.
#[derive(Debug, Clone, Copy)]
struct Fed {
    row: usize,
    coef: f64,
    n: f64,
    dn: (f64, f64, f64),
}

/// Air: `g_a = a κ` with `κ = (p_ref / p)^(1/n) e_oil / (n p)`, `E = e_oil / (1 + g_a)`.
fn air_kappa(air: &EntrainedAir, e_oil: f64, p: f64) -> f64 {
    (air.p_ref / p).powf(1.0 / air.n) * e_oil / (air.n * p)
}

/// A rig parameter with an analytic `∂f/∂p` ([`ParamPieces::derivative_of`]), resolved
/// from its name once ([`Param::of`], the one place that spells the names here).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// `m_r`.
    MR,
    /// `c_eta`.
    CEta,
    /// `f_r`.
    FR,
    /// `f_c`.
    FC,
    /// `f_s`.
    FS,
    /// `v_st`.
    VSt,
    /// `v_s`.
    VS,
    /// `v_h0`.
    VH0,
    /// `v_p0`.
    VP0,
    /// `stroke`.
    Stroke,
    /// `s_h`.
    SH,
    /// `s_p`.
    SP,
    /// `e_oil`.
    EOil,
    /// `air_fraction`.
    AirFraction,
    /// `g_leak`.
    GLeak,
    /// `spool_overlap`: the port's opening at a given spool opening.
    Overlap,
    /// `supply_droop`: the fed chamber's supply pressure.
    SupplyDroop,
    /// `s_nh`.
    SNh,
    /// `rho`.
    Rho,
    /// `dp_lam`.
    DpLam,
    /// `s_np`.
    SNp,
    /// `t_a_k`.
    TaK,
    /// `r_gas`.
    RGas,
    /// `p_a`.
    PA,
    /// `p_0`.
    P0,
    /// `chi`: the chambers' adiabatic exponent, the valve's flow function and coefficient,
    /// and the entrained air's polytropic exponent.
    Chi,
    /// `z_lam`: the valve's linear threshold.
    ZLam,
    /// `p_hc`, `spool_tau`, `spool_wn`, `spool_zeta`, `sensor_delay`: not in `f` at fixed
    /// `x` and `u` (`∂f/∂p = 0`; they act through the start, the opening, the sampling).
    Zero,
}

impl Param {
    /// The parameter called `name`; `None` for unknown names.
    pub fn of(name: &str) -> Option<Param> {
        Some(match name {
            "m_r" => Param::MR,
            "c_eta" => Param::CEta,
            "f_r" => Param::FR,
            "f_c" => Param::FC,
            "f_s" => Param::FS,
            "v_st" => Param::VSt,
            "v_s" => Param::VS,
            "v_h0" => Param::VH0,
            "v_p0" => Param::VP0,
            "stroke" => Param::Stroke,
            "s_h" => Param::SH,
            "s_p" => Param::SP,
            "e_oil" => Param::EOil,
            "air_fraction" => Param::AirFraction,
            "g_leak" => Param::GLeak,
            "spool_overlap" => Param::Overlap,
            "supply_droop" => Param::SupplyDroop,
            "s_nh" => Param::SNh,
            "rho" => Param::Rho,
            "dp_lam" => Param::DpLam,
            "s_np" => Param::SNp,
            "t_a_k" => Param::TaK,
            "r_gas" => Param::RGas,
            "p_a" => Param::PA,
            "p_0" => Param::P0,
            "chi" => Param::Chi,
            "z_lam" => Param::ZLam,
            "p_hc" | "spool_tau" | "spool_wn" | "spool_zeta" | "sensor_delay" => Param::Zero,
            // The thermal law moves the run's c_eta and e_oil before the run
            // (`crate::thermal::at_oil_temp`): the coefficients are not in `f`.
            "thermal_k_eta" | "thermal_k_oil" => Param::Zero,
            _ => return None,
        })
    }
}

impl ParamPieces<'_> {
    /// `∂f/∂p` for the rig parameter `name` (the contract of
    /// [`Model::rhs_param_derivative`]).
    pub fn derivative(&self, name: &str) -> Option<State> {
        Param::of(name).map(|p| self.derivative_of(p))
    }

    /// `∂f/∂p` for a parameter resolved once ([`Param::of`]): the sensitivities take it
    /// six times per column and step, where matching the name cost a fifth of the call.
    pub fn derivative_of(&self, which: Param) -> State {
        let model = self.model;
        let r = &model.rig;
        let (x, u, free, f) = (&self.x, self.u, self.free, &self.f);
        let (y, v) = (x[Y], x[V]);
        let (vh1, vh2, vp1, vp2) = self.vols;
        let c = r.stroke;
        let (dp, q, q_thr) = (self.dp, self.q, self.q_thr);
        let (m1, dm1_da, m2, dm2_db) = self.m;
        let (e1, e2) = self.e;
        let sv = r.s_h * v;
        let mut d = State::zeros();
        // Oil flow q changed by dq: the hydraulic rows.
        let by_q = |d: &mut State, dq: f64| {
            d[PH1] = -e1 / vh1 * dq;
            d[PH2] = e2 / vh2 * dq;
        };
        // Effective moduli changed by (de1, de2).
        let by_e = |d: &mut State, de1: f64, de2: f64| {
            d[PH1] = de1 / vh1 * (sv - q);
            d[PH2] = de2 / vh2 * (q - sv);
        };
        // Net force on the load changed by df (free motion only).
        let by_force = |d: &mut State, df: f64| {
            if free {
                d[V] = df / r.m_r;
            }
        };
        // The friction curve's parameter derivatives, from its definition in `friction`:
        // `(tanh(v/v_s), v/v_st, exp(−(v/v_st)²))`, evaluated for those columns only (a
        // `tanh` and an `exp` were a third of `param_pieces` for the other columns).
        let friction = || {
            let w = v / r.v_st;
            let (th, g) = ((v / r.v_s).tanh(), (-w * w).exp());
            let f_s = r.static_friction();
            (th, w, g, f_s, r.f_c + (f_s - r.f_c) * g)
        };
        let air = self.air;
        let kappa = |p: f64| match self.kappa {
            Some((k1, _)) if p == x[PH1] => k1,
            Some((_, k2)) if p == x[PH2] => k2,
            _ => air_kappa(&air, r.e_oil, p),
        };
        let de_da = |p: f64| {
            let k = kappa(p);
            -r.e_oil * k / (1.0 + air.fraction * k).powi(2)
        };
        match which {
            Param::MR => by_force(&mut d, -f[V]),
            Param::CEta => by_force(&mut d, -v),
            Param::FR => by_force(&mut d, -1.0),
            Param::FC => {
                let (th, _, g, _, _) = friction();
                by_force(&mut d, -th * if r.f_s.is_some() { 1.0 - g } else { 1.0 })
            }
            Param::FS => {
                let (th, _, g, _, _) = friction();
                by_force(&mut d, -th * g)
            }
            Param::VSt => {
                let (th, w, g, f_s, _) = friction();
                by_force(&mut d, -th * (f_s - r.f_c) * g * 2.0 * w * w / r.v_st)
            }
            Param::VS => {
                let (th, _, _, _, level) = friction();
                by_force(&mut d, level * (1.0 - th * th) * v / (r.v_s * r.v_s))
            }
            Param::VH0 => {
                d[PH1] = -f[PH1] / vh1;
                d[PH2] = -f[PH2] / vh2;
            }
            Param::VP0 => {
                d[PP1] = -f[PP1] / vp1;
                d[PP2] = -f[PP2] / vp2;
            }
            Param::Stroke => {
                d[PH1] = -f[PH1] * r.s_h / vh1;
                d[PP2] = -f[PP2] * r.s_p / vp2;
            }
            Param::SH => {
                by_force(&mut d, -dp);
                d[PH1] = e1 * (v / vh1 - (sv - q) * (c - y) / (vh1 * vh1));
                d[PH2] = e2 * (-v / vh2 - (q - sv) * y / (vh2 * vh2));
            }
            Param::SP => {
                by_force(&mut d, x[PP1] - x[PP2]);
                d[PP1] = -f[PP1] * y / vp1 - r.chi / vp1 * x[PP1] * v;
                d[PP2] = -f[PP2] * (c - y) / vp2 + r.chi / vp2 * x[PP2] * v;
            }
            Param::EOil => {
                // E = e_oil / (1 + κ a e_oil/e_oil ...): dE/de_oil = 1 / (1 + g_a)^2.
                let de = |p: f64| (1.0 + air.fraction * kappa(p)).powi(-2);
                if model.air.is_some() {
                    by_e(&mut d, de(x[PH1]), de(x[PH2]));
                } else {
                    by_e(&mut d, 1.0, 1.0);
                }
            }
            Param::AirFraction => by_e(&mut d, de_da(x[PH1]), de_da(x[PH2])),
            Param::GLeak => by_q(&mut d, dp),
            Param::Overlap => by_q(
                &mut d,
                self.per_u * model.port_doverlap(self.u_spool, self.open),
            ),
            // A logged supply is the datum the droop would model: no droop acts.
            Param::SupplyDroop if self.logged => {}
            Param::SupplyDroop => {
                // Off (a stiff supply), the pieces skip the fed chamber: taken here.
                let fed = self
                    .fed
                    .unwrap_or_else(|| model.fed(x, vp1, vp2, dm1_da, dm2_db));
                d[fed.row] = -fed.coef * fed.n * fed.n.abs();
            }
            Param::SNh => by_q(
                &mut d,
                u * (2.0 / r.rho).sqrt()
                    * dp
                    * (dp * dp + r.dp_lam * r.dp_lam).sqrt().sqrt().recip(),
            ),
            Param::Rho => by_q(&mut d, -q_thr / (2.0 * r.rho)),
            Param::DpLam => by_q(
                &mut d,
                -q_thr * r.dp_lam / (2.0 * (dp * dp + r.dp_lam * r.dp_lam)),
            ),
            Param::SNp => {
                d[PP1] = r.chi / vp1 * m1 * model.rt / r.s_np;
                d[PP2] = -r.chi / vp2 * m2 * model.rt / r.s_np;
            }
            // m rt ∝ sqrt(T_a) and ∝ sqrt(R) (K ∝ R^-1/2, the valve ∝ T_a^-1/2, rt ∝ R T_a).
            Param::TaK | Param::RGas => {
                let p = if which == Param::TaK {
                    r.t_a_k
                } else {
                    r.r_gas
                };
                d[PP1] = r.chi / vp1 * m1 * model.rt / (2.0 * p);
                d[PP2] = -r.chi / vp2 * m2 * model.rt / (2.0 * p);
            }
            Param::PA | Param::P0 => {
                // The valve's upstream of P1 and downstream of P2 are p_a or p_0 by the valve
                // position; p_0 is also the reference pressure of the entrained air.
                let (up1, down2) = if model.valve > 0 {
                    (Param::PA, Param::P0)
                } else {
                    (Param::P0, Param::PA)
                };
                if which == up1 {
                    d[PP1] = r.chi / vp1 * model.rt * dm1_da;
                }
                if which == down2 {
                    d[PP2] = -r.chi / vp2 * model.rt * dm2_db;
                }
                // The drooped supply moves with p_a through the normalised flow too.
                if let (Param::PA, Some(fed)) = (which, self.fed) {
                    d[fed.row] += fed.coef * droop_slope(r.supply_droop, &fed, fed.dn.0);
                }
                if which == Param::P0 && model.air.is_some() {
                    // g_a ∝ p_ref^(1/n): dE/dp_ref = -E g_a / (n p_ref (1 + g_a)).
                    let de = |p: f64| {
                        let ga = air.fraction * kappa(p);
                        -r.e_oil * ga / ((1.0 + ga).powi(2) * air.n * air.p_ref)
                    };
                    by_e(&mut d, de(x[PH1]), de(x[PH2]));
                }
            }
            Param::ZLam => {
                let (up1, down2) = self.ports;
                d[PP1] = r.chi / vp1 * model.rt * model.valve_flow_dzlam(up1, x[PP1]);
                d[PP2] = -r.chi / vp2 * model.rt * model.valve_flow_dzlam(x[PP2], down2);
                if let Some(fed) = self.fed {
                    d[fed.row] += fed.coef * droop_slope(r.supply_droop, &fed, fed.dn.2);
                }
            }
            Param::Chi => {
                // `f_p = chi (..)/V_p`: the factor itself and the flows inside.
                let (up1, down2) = self.ports;
                let dm1 = model.valve_flow_dchi(up1, x[PP1]);
                let dm2 = model.valve_flow_dchi(x[PP2], down2);
                d[PP1] = f[PP1] / r.chi + r.chi / vp1 * model.rt * dm1;
                d[PP2] = f[PP2] / r.chi - r.chi / vp2 * model.rt * dm2;
                if let Some(fed) = self.fed {
                    d[fed.row] += fed.coef * droop_slope(r.supply_droop, &fed, fed.dn.1);
                }
                // The rig's air is compressed with the rig's exponent
                // (`EntrainedAir::for_rig`), so its `n` moves with `chi` too.
                if model.air.is_some_and(|a| a.n == r.chi) {
                    // The bubbles' exponent n = chi: κ ∝ (p_ref/p)^(1/n)/n, so
                    // ∂κ/∂n = −κ (ln(p_ref/p)/n + 1)/n and ∂E/∂n = −e_oil a ∂κ/∂n/(1 + a κ)².
                    let de = |p: f64| {
                        let k = kappa(p);
                        let dk = -k * ((air.p_ref / p).ln() / air.n + 1.0) / air.n;
                        -r.e_oil * air.fraction * dk / (1.0 + air.fraction * k).powi(2)
                    };
                    d[PH1] = de(x[PH1]) / vh1 * (sv - q);
                    d[PH2] = de(x[PH2]) / vh2 * (q - sv);
                }
            }
            Param::Zero => {}
        }
        d
    }
}

/// `∂p_s/∂p` of the drooped supply `p_a − droop n |n|` through `n` ([`Model::supply_at`]),
/// for `dn = ∂n/∂p`.
fn droop_slope(droop: f64, fed: &Fed, dn: f64) -> f64 {
    -2.0 * droop * fed.n.abs() * dn
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_states() -> Vec<State> {
        vec![
            State::new(0.02, 0.0, 5.3e5, 2.2e5, 6.99e5, 1.014e5),
            State::new(0.13, 0.06, 5.35e5, 2.2e5, 6.9984e5, 1.01323e5),
            State::new(0.3, -0.03, 3.0e5, 4.0e5, 3.0e5, 5.0e5),
            State::new(0.25, 0.001, 4.0005e5, 4.0e5, 6.5e5, 2.0e5),
            State::new(0.45, 0.1, 5.0e5, 4.9995e5, 1.5e5, 6.999e5),
        ]
    }

    /// The flow law's parameter derivatives against values computed apart from this code:
    /// mpmath at 40 digits, differentiating the closed form of docs/model.md
    /// (`mp.dps = 40; diff(lambda c: N(c, 0.999, z), 1.4)` with `N` written out from `b`,
    /// `ψ` and the linear branch), on the subsonic and the linear branch.
    #[test]
    fn flow_law_parameter_derivatives_match_arbitrary_precision_values() {
        let law = FlowLaw::new(1.4, 0.999);
        let z_lin = 699_840.0 / 700_000.0;
        let cases = [
            (law.dn_dchi(z_lin).0, -0.003_674_471_844_963_76),
            (law.dn_dchi(0.93).0, -0.115_017_726_909_487_2),
            (law.dn_dzlam(z_lin), 7.468_260_318_386_44),
        ];
        for (got, want) in cases {
            assert!((got - want).abs() <= 1e-10 * want.abs(), "{got} vs {want}");
        }
        // Choked: N = 1 whatever the exponent; subsonic: the threshold does not enter.
        assert_eq!(law.dn_dchi(0.3), (0.0, 1.0));
        assert_eq!(law.dn_dzlam(0.93), 0.0);
    }

    #[test]
    fn flow_law_constants_match_spec() {
        let law = FlowLaw::new(1.4, 0.999);
        assert!((law.critical_ratio() - 0.528).abs() < 5e-4);
        assert!((law.continuity_constant() - 3.864).abs() < 1e-3);
        let m = Model::new(Rig::reference(), 1);
        let k = m.c_valve * m.rig.t_a_k.sqrt() / m.rig.s_np;
        assert!((k - 0.0404).abs() < 1e-4, "K = {k}");
        // N is continuous at b and at z_lam.
        let b = law.critical_ratio();
        assert!((law.eval(b + 1e-12).0 - 1.0).abs() < 1e-6);
        let zl = 0.999;
        assert!((law.eval(zl + 1e-13).0 - law.eval(zl).0).abs() < 1e-9);
    }

    #[test]
    fn valve_flow_is_antisymmetric_and_smooth_at_zero_drop() {
        let m = Model::new(Rig::reference(), 1);
        for &(a, b) in &[(7e5, 3e5), (2e5, 1.9e5), (1.013e5, 1.0131e5)] {
            let (f, _, _) = m.valve_flow(a, b);
            let (g, _, _) = m.valve_flow(b, a);
            assert!((f + g).abs() <= 1e-15 * f.abs().max(1e-30));
        }
        let (f, da, db) = m.valve_flow(5e5, 5e5);
        assert_eq!(f, 0.0);
        assert!(da > 0.0 && db < 0.0 && (da + db).abs() < 1e-12 * da);
    }

    /// The analytic Jacobian and throttle derivative of `m` against central differences,
    /// at every sample state and three openings.
    fn assert_jacobian_matches_finite_differences(m: &Model) {
        let valve = m.valve;
        for x in sample_states() {
            for &u in &[0.0, 0.37, 1.0] {
                let (j, f_u) = m.jacobian(u, Motion::Free, &x);
                let scale = State::new(1e-3, 1e-3, 1e5, 1e5, 1e5, 1e5);
                for k in 0..6 {
                    let h = 1e-6 * scale[k];
                    let mut xp = x;
                    let mut xm = x;
                    xp[k] += h;
                    xm[k] -= h;
                    let col =
                        (m.rhs(u, Motion::Free, &xp) - m.rhs(u, Motion::Free, &xm)) / (2.0 * h);
                    for i in 0..6 {
                        let (want, got) = (col[i], j[(i, k)]);
                        let tol = 1e-5 * want.abs().max(1e-6 * j.row(i).abs().max());
                        assert!(
                            (got - want).abs() <= tol,
                            "valve {valve} u {u} J[{i},{k}] = {got}, fd {want}, x = {x:?}"
                        );
                    }
                }
                let h = 1e-7;
                let du =
                    (m.rhs(u + h, Motion::Free, &x) - m.rhs(u - h, Motion::Free, &x)) / (2.0 * h);
                for i in 0..6 {
                    assert!(
                        (du[i] - f_u[i]).abs() <= 1e-6 * du[i].abs().max(1e-9),
                        "valve {valve} u {u} f_u[{i}]"
                    );
                }
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for valve in [1i8, -1] {
            let mut rig = Rig::reference();
            rig.f_c = 15.0;
            assert_jacobian_matches_finite_differences(&Model::new(rig, valve));
        }
    }

    #[test]
    fn jacobian_with_entrained_air_matches_finite_differences() {
        for valve in [1i8, -1] {
            let mut rig = Rig::reference();
            rig.f_c = 15.0;
            let m = Model::new(rig, valve).with_air(EntrainedAir::for_rig(0.004, &rig));
            assert_jacobian_matches_finite_differences(&m);
        }
    }

    /// Air, leakage and a Stribeck curve (f_s != f_c) whose bump spans the sample
    /// states' velocities (0, 1 mm/s, 3 cm/s, 6 cm/s, 10 cm/s).
    fn rig_with_every_effect() -> Rig {
        let mut rig = Rig::reference();
        rig.f_c = 15.0;
        rig.f_s = Some(40.0);
        rig.v_st = 0.02;
        rig.air_fraction = 0.002;
        rig.g_leak = 3e-13;
        // 3 % overlap (the openings 0.37 and 1 open the port, 0 does not) and a supply
        // that droops by 0.25 bar at choked flow.
        rig.spool_overlap = 0.03;
        rig.supply_droop = 2.5e4;
        rig
    }

    #[test]
    fn the_jacobian_has_the_pattern_jac_mul_assumes() {
        // Model::jac_mul multiplies by JAC_PATTERN's entries only: the Jacobian must be
        // exactly zero elsewhere, on every sample state, both valves, free and held, with
        // and without the effects, at three openings; and on the pattern the product is
        // the dense one (same sums, same order).
        let probe = State::new(0.7, -1.3, 2.9, 0.31, -5.0, 1.1e-3);
        for rig in [Rig::reference(), rig_with_every_effect()] {
            for valve in [1i8, -1] {
                let m = Model::new(rig, valve);
                for x in sample_states() {
                    for motion in [Motion::Free, Motion::AtBottom, Motion::AtTop] {
                        for u in [0.0, 0.3, 1.0] {
                            let (j, _) = m.jacobian(u, motion, &x);
                            for (r, row) in JAC_PATTERN.iter().enumerate() {
                                for (c, &on) in row.iter().enumerate() {
                                    assert!(on || j[(r, c)] == 0.0, "J[{r}][{c}] at {x:?}");
                                }
                            }
                            assert_eq!(Model::jac_mul(&j, &probe), j * probe, "at {x:?}");
                            assert_eq!(Model::jac_mul(&j, &x), j * x, "at {x:?}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn jacobian_with_every_effect_matches_finite_differences() {
        // Air, leakage and a Stribeck curve (f_s != f_c) whose bump spans the sample
        // states' velocities (0, 1 mm/s, 3 cm/s, 6 cm/s, 10 cm/s).
        for valve in [1i8, -1] {
            assert_jacobian_matches_finite_differences(&Model::new(rig_with_every_effect(), valve));
        }
    }

    /// Every rig parameter's `∂f/∂p` against central differences of the right-hand side,
    /// with and without the effects, both valves, free and held, three openings: every
    /// parameter has one (no finite-difference fallback remains).
    #[test]
    fn parameter_derivatives_match_finite_differences() {
        let effects = rig_with_every_effect();
        let mut coulomb = Rig::reference();
        coulomb.f_c = 15.0;
        let mut fallbacks = vec![];
        for base in [Rig::reference(), coulomb, effects] {
            for valve in [1i8, -1] {
                let m = Model::new(base, valve);
                for info in crate::params::PARAMS {
                    let name = info.name;
                    let value = base.get(name).unwrap();
                    // The flow function's parameters: near z = 1 its `ψ = z^e1 − z^e2`
                    // cancels to ~1e-13 relative, which a step of 1e-6 turns into
                    // differences good to only 1e-4 (measured on the valve flow at
                    // z = 0.9998), so those two take a five-point stencil (truncation
                    // O(h⁴)) with steps that stay inside each branch of the sample states.
                    let wide = match name {
                        "chi" => Some(1e-3),
                        "z_lam" => Some(5e-6),
                        _ => None,
                    };
                    // The droop moves the supply by `droop n²`, small beside the chamber's
                    // rate near `z = 1`: a step of 1e-6 of its scale (0.01 Pa) would leave
                    // the difference to rounding, so it takes 1 Pa.
                    let step = match name {
                        "supply_droop" => 1e-4,
                        _ => 1e-6,
                    };
                    let h = wide.unwrap_or(step) * value.abs().max(info.scale);
                    let at = |dv: f64| {
                        let mut r = base;
                        *r.get_mut(name).unwrap() = value + dv;
                        Model::new(r, valve)
                    };
                    let (mp, mm) = (at(h), at(-h));
                    // On the floor of its domain (an effect off at 0) a parameter is
                    // differentiated from above, by a one-sided second-order difference:
                    // below it the overlap would open a closed port.
                    let at_floor = value - 2.0 * h < info.rule.domain().0;
                    let (mp2, mm2) = (at(2.0 * h), at(-2.0 * h));
                    for x in sample_states() {
                        for motion in [Motion::Free, Motion::AtTop] {
                            for &u in &[0.0, 0.37, 1.0] {
                                let Some(d) = m.rhs_param_derivative(name, u, motion, &x) else {
                                    fallbacks.push(name);
                                    continue;
                                };
                                let f = |m: &Model| m.rhs(u, motion, &x);
                                let fd = if wide.is_some() {
                                    (f(&mm2) - f(&mp2) + (f(&mp) - f(&mm)) * 8.0) / (12.0 * h)
                                } else if at_floor {
                                    (f(&mp) * 4.0 - f(&m) * 3.0 - f(&mp2)) / (2.0 * h)
                                } else {
                                    (f(&mp) - f(&mm)) / (2.0 * h)
                                };
                                let f = m.rhs(u, motion, &x);
                                let scale = value.abs().max(info.scale);
                                for i in 0..6 {
                                    let (got, want) = (d[i] * scale, fd[i] * scale);
                                    let tol = 1e-6 * want.abs() + 1e-7 * f[i].abs() + 1e-12;
                                    assert!(
                                        (got - want).abs() <= tol,
                                        "{name} valve {valve} {motion:?} u {u} row {i}: {got:e} vs fd {want:e}, x {x:?}"
                                    );
                                }
                            }
                        }
                    }
                }
            }
        }
        fallbacks.sort();
        fallbacks.dedup();
        assert!(fallbacks.is_empty(), "{fallbacks:?}");
    }

    #[test]
    fn leakage_moves_oil_from_the_higher_to_the_lower_pressure() {
        let mut rig = Rig::reference();
        rig.g_leak = 1e-13;
        let m = Model::new(rig, 1);
        let x = State::new(0.2, 0.0, 5.3e5, 2.2e5, 6.9e5, 1.02e5);
        // Closed throttle: q is the leak alone, and the oil lost by H1 is gained by H2.
        assert_eq!(m.flows(0.0, &x).q, 1e-13 * 3.1e5);
        let dx = m.rhs(0.0, Motion::Free, &x);
        let (vh1, vh2, _, _) = m.volumes(x[Y]);
        let out1 = dx[PH1] * vh1 / rig.e_oil;
        let in2 = dx[PH2] * vh2 / rig.e_oil;
        assert!((out1 + in2).abs() < 1e-12 * in2.abs() && in2 > 0.0);
    }

    #[test]
    fn entrained_air_modulus_reduces_to_e_oil_and_has_the_right_slope() {
        let rig = Rig::reference();
        let none = EntrainedAir::for_rig(0.0, &rig);
        for p in [1e4, 2.2e5, 5.35e5, 2e6] {
            assert_eq!(none.modulus(rig.e_oil, p), (rig.e_oil, 0.0));
        }
        // A zero fraction leaves the model bit for bit as it was.
        let plain = Model::new(rig, 1);
        let zero = Model::new(rig, 1).with_air(none);
        assert!(zero.air().is_none());
        for x in sample_states() {
            assert_eq!(
                plain.rhs(0.4, Motion::Free, &x),
                zero.rhs(0.4, Motion::Free, &x)
            );
        }
        let air = EntrainedAir::for_rig(0.002, &rig);
        let mut prev = 0.0;
        for p in [5e4, 1e5, 2.2e5, 5.35e5, 1e6, 1e7, 1e9] {
            let (e, de) = air.modulus(rig.e_oil, p);
            assert!(e > prev && e < rig.e_oil && de > 0.0, "p = {p}: E = {e}");
            prev = e;
            let h = 1e-4 * p;
            let fd =
                (air.modulus(rig.e_oil, p + h).0 - air.modulus(rig.e_oil, p - h).0) / (2.0 * h);
            assert!((fd - de).abs() < 1e-6 * de, "p = {p}: {de} vs fd {fd}");
        }
        // Large pressures squeeze the bubbles away; tiny fractions vanish smoothly.
        assert!((air.modulus(rig.e_oil, 1e9).0 / rig.e_oil - 1.0).abs() < 1e-4);
        let tiny = EntrainedAir::for_rig(1e-12, &rig);
        assert!((tiny.modulus(rig.e_oil, 2.2e5).0 / rig.e_oil - 1.0).abs() < 1e-8);
        // Continuous to zero at p = 0.
        assert!(air.modulus(rig.e_oil, 1.0).0 < 1e-9 * rig.e_oil);
        assert_eq!(air.modulus(rig.e_oil, -5.0), (0.0, 0.0));
    }

    #[test]
    fn closed_throttle_conserves_oil_with_entrained_air() {
        let rig = Rig::reference();
        assert_closed_throttle_conserves_oil(
            &Model::new(rig, 1).with_air(EntrainedAir::for_rig(0.003, &rig)),
        );
    }

    #[test]
    fn initial_state_is_in_static_balance() {
        // For every start of the chambers: no net force on the load at rest, and the
        // precharge is the chambers' volume-weighted mean pressure (the balance moves no
        // oil, to first order, between the chambers and the precharge).
        let r = Rig::reference();
        for valve in [1i8, -1] {
            let m = Model::new(r, valve);
            for chambers in Chambers::ALL {
                for y0 in [0.0, 0.02, 0.25, 0.5] {
                    let x = m.initial_state_with(y0, chambers);
                    let what = format!("valve {valve}, {}, y0 {y0}", chambers.name());
                    assert_eq!((x[Y], x[V]), (y0, 0.0), "{what}");
                    assert_eq!((x[PP1], x[PP2]), chambers.pressures(&r, valve), "{what}");
                    assert!(m.static_force(&x).abs() < 1e-9, "{what}");
                    let (vh1, vh2, _, _) = m.volumes(y0);
                    let mean_excess = vh1 * (x[PH1] - r.p_hc) + vh2 * (x[PH2] - r.p_hc);
                    assert!(mean_excess.abs() < 1e-9 * r.p_hc * (vh1 + vh2), "{what}");
                }
            }
            assert_eq!(
                m.initial_state(0.1),
                m.initial_state_with(0.1, Chambers::Settled)
            );
        }
        // Which chamber holds the supply: the driving one, the other one, neither.
        let p = |c: Chambers| c.pressures(&r, 1);
        assert_eq!(p(Chambers::Settled), (r.p_a, r.p_0));
        assert_eq!(p(Chambers::Reversed), (r.p_0, r.p_a));
        assert_eq!(p(Chambers::Exhausted), (r.p_0, r.p_0));
        assert_eq!(Chambers::Reversed.pressures(&r, -1), (r.p_a, r.p_0));
    }

    #[test]
    fn the_base_models_right_hand_side_is_the_general_one_bit_for_bit() {
        // `rhs` takes a shortcut for the base model (no friction, leakage or air): the
        // same expressions without the terms that are exactly zero there, so the same bits
        // as the general body on every state, opening, motion and both valves.
        for valve in [1, -1] {
            let plain = Model::new(Rig::reference(), valve);
            assert!(plain.plain);
            let general = Model {
                plain: false,
                ..plain
            };
            for x in sample_states() {
                for u in [0.0, 0.37, 1.0] {
                    for motion in [Motion::Free, Motion::AtTop, Motion::AtBottom] {
                        let (a, b) = (plain.rhs(u, motion, &x), general.rhs(u, motion, &x));
                        let bits = |s: State| s.map(f64::to_bits);
                        assert_eq!(bits(a), bits(b), "{x} u {u} {motion:?}");
                    }
                }
            }
        }
        // Any effect turns the shortcut off.
        let mut rig = Rig::reference();
        for set in [
            |r: &mut Rig| r.f_c = 10.0,
            |r: &mut Rig| r.f_s = Some(5.0),
            |r: &mut Rig| r.g_leak = 1e-12,
            |r: &mut Rig| r.air_fraction = 0.01,
            |r: &mut Rig| r.supply_droop = 1e4,
        ] {
            let mut r = rig;
            set(&mut r);
            assert!(!Model::new(r, 1).plain);
        }
        rig.air_fraction = 0.0;
        let air = EntrainedAir::for_rig(0.01, &rig);
        assert!(!Model::new(rig, 1).with_air(air).plain);
    }

    #[test]
    fn closed_throttle_conserves_oil_in_each_chamber() {
        assert_closed_throttle_conserves_oil(&Model::new(Rig::reference(), 1));
    }

    /// With the throttle closed (q = 0) no oil enters or leaves either chamber: the
    /// directional derivative of each chamber's oil content along the motion vanishes,
    /// relative to the flux the moving piston displaces.
    fn assert_closed_throttle_conserves_oil(m: &Model) {
        let x = State::new(0.2, 0.05, 5.3e5, 2.2e5, 6.9e5, 1.02e5);
        let dx = m.rhs(0.0, Motion::Free, &x);
        let h = 1e-6;
        let a = m.oil_content(&(x + dx * h));
        let b = m.oil_content(&(x - dx * h));
        let flux = m.rig.s_h * x[V];
        assert!(((a.0 - b.0) / (2.0 * h)).abs() < 1e-7 * flux);
        assert!(((a.1 - b.1) / (2.0 * h)).abs() < 1e-7 * flux);
    }
    /// The flow law from one `powf` against the two-`powf` form it replaced, over the
    /// whole subsonic range `(b, 1)` for air and for a monatomic and a near-isothermal gas.
    /// Both compute `psi = z^e1 - z^e2` from powers within about two ulp, so they can differ
    /// by a few ulp of `z^e1` in `psi`, which the square root halves relative to `N`: the
    /// bound is `4 eps (z^e1 / psi) N + 2 ulp(N)`. That factor `z^e1 / psi` (the cancellation
    /// of the difference, 1 for z near b, 3.5e3 at z = 0.999) is the same for both forms.
    #[test]
    fn one_pow_flow_law_matches_the_two_pow_form() {
        for chi in [1.4, 1.67, 1.05] {
            let law = FlowLaw::new(chi, 1.0);
            let (b, e1, e2) = (law.critical_ratio(), 2.0 / chi, (chi + 1.0) / chi);
            let two_pow = |z: f64| {
                let psi = z.powf(e1) - z.powf(e2);
                let psi_b = b.powf(e1) - b.powf(e2);
                (psi.max(0.0) / psi_b).sqrt()
            };
            let n = 200_000;
            for i in 1..n {
                let z = b + (1.0 - b) * i as f64 / n as f64;
                let (got, dn) = law.eval(z);
                let want = two_pow(z);
                let a = z.powf(e1);
                let cancel = a / (a - z.powf(e2));
                let allowed = 4.0 * f64::EPSILON * cancel * want + 2.0 * f64::EPSILON * want;
                let diff = (got - want).abs();
                assert!(diff <= allowed, "chi {chi} z {z}: {got} vs {want}");
                // The derivative against a central difference of the law itself.
                if i % 1000 == 0 && z < 0.999 {
                    let h = 1e-7;
                    let fd = (law.eval(z + h).0 - law.eval(z - h).0) / (2.0 * h);
                    assert!(
                        (fd - dn).abs() <= 1e-6 * dn.abs().max(1.0),
                        "chi {chi} z {z}"
                    );
                }
            }
        }
    }

    /// `W = ig I - J` of `m` at every sample state, free and held, three openings.
    fn iteration_matrices(m: &Model, igs: &[f64]) -> Vec<(Jac, f64)> {
        let mut out = vec![];
        for x in sample_states() {
            for motion in [Motion::Free, Motion::AtTop] {
                for &u in &[0.0, 0.37, 1.0] {
                    let (j, _) = m.jacobian(u, motion, &x);
                    out.extend(igs.iter().map(|&ig| (j, ig)));
                }
            }
        }
        out
    }

    /// Normwise backward error of `x` as a solution of `W x = b` in the states' natural
    /// scales `d` (Rigal and Gaches, Higham §7.1): with `D = diag(d)` and the scaled system
    /// `(D^-1 W D) (D^-1 x) = D^-1 b`, `||r|| / (||W_s|| ||x_s|| + ||b_s||)` in the max norm.
    fn backward_error(w: &Jac, x: &State, b: &State, d: &State) -> f64 {
        let r = (w * x - b).component_div(d);
        let ws = Jac::from_fn(|i, k| w[(i, k)] * d[k] / d[i]);
        let norm_w = (0..6).map(|i| ws.row(i).abs().sum()).fold(0.0, f64::max);
        r.amax() / (norm_w * x.component_div(d).amax() + b.component_div(d).amax())
    }

    #[test]
    fn the_structured_factorisation_solves_like_the_pivoting_lu() {
        // Steps from 1 ns to 10 s (ig = 4/h), beyond both ends of what the integrator takes
        // (h_max = 50 ms except at rest, where the throttle is shut). Measured: with steps up
        // to 1 ms the structured solve is backward stable to eps in the natural scales,
        // where the old pivoting LU, which picks pivots by magnitudes in mixed units, loses
        // six or seven digits (1e-11 to 1e-9); with longer steps the throttle's stiffness
        // makes both lose about as much (1e-11), the structured one never more.
        let igs: Vec<f64> = (0..=10).map(|k| 4.0 / 10f64.powi(k - 9)).collect();
        let effects = rig_with_every_effect();
        // Per ig: (structured, matrices, worst structured, worst pivoting backward error),
        // and the structured count of the base model (no entrained air).
        let mut per: Vec<(usize, usize, f64, f64)> = vec![(0, 0, 0.0, 0.0); igs.len()];
        let mut base = vec![0usize; igs.len()];
        for rig in [Rig::reference(), effects] {
            for valve in [1i8, -1] {
                let m = Model::new(rig, valve);
                let d = State::new(rig.stroke, 0.1, rig.p_a, rig.p_a, rig.p_a, rig.p_a);
                for (j, ig) in iteration_matrices(&m, &igs) {
                    let slot = &mut per[igs.iter().position(|&g| g == ig).unwrap()];
                    let w = Jac::identity() * ig - j;
                    let fast = <RigLu as Factor<6>>::factor(&j, ig).unwrap();
                    let dense = Lu::of(&w).unwrap();
                    slot.0 += fast.is_structured() as usize;
                    slot.1 += 1;
                    if rig.air_fraction == 0.0 && fast.is_structured() {
                        base[igs.iter().position(|&g| g == ig).unwrap()] += 1;
                    }
                    for k in 0..7 {
                        // Unit right-hand sides in the natural scales, and a mixed one.
                        let b = if k < 6 {
                            State::from_fn(|i, _| if i == k { d[i] } else { 0.0 })
                        } else {
                            State::from_fn(|i, _| d[i] * (1.0 + i as f64) * 0.3)
                        };
                        let be = backward_error(&w, &fast.solve(b), &b, &d);
                        let bd = backward_error(&w, &dense.solve(b), &b, &d);
                        slot.2 = slot.2.max(be);
                        slot.3 = slot.3.max(bd);
                    }
                }
            }
        }
        for ((&ig, &(structured, total, fast, dense)), &plain) in igs.iter().zip(&per).zip(&base) {
            let what = format!("ig {ig:e}: {structured}/{total} structured, {fast:e} vs {dense:e}");
            assert!(
                fast <= dense.max(4.0 * f64::EPSILON) && fast < 1e-10,
                "{what}"
            );
            if ig >= 4e3 {
                assert!(fast <= 4.0 * f64::EPSILON, "{what}");
            }
            // Within the step limit every matrix of the base model takes the fixed order;
            // with entrained air, whose dE/dp term is not dissipative, the 10 ms steps at
            // the fastest sample states fall back to pivoting, the 1 ms steps do not.
            if ig >= 4.0 / 0.05 {
                assert_eq!(plain, total / 2, "{what}");
            }
            if ig >= 4e3 {
                assert_eq!(structured, total, "{what}");
            }
        }
    }

    #[test]
    fn the_structured_factorisation_falls_back_where_a_pivot_is_small() {
        let m = Model::new(Rig::reference(), 1);
        let x = sample_states()[1];
        let (j, _) = m.jacobian(0.37, Motion::Free, &x);
        let ig = 40.0;
        // A chamber whose own-pressure term eats the whole margin (a long step on a fast-
        // shrinking chamber): the pivot ig - J_p1p1 is small, the pivoting LU takes over.
        let mut bad = j;
        bad[(PP1, PP1)] = ig * 0.9;
        // A term outside the pattern (a future model's spring on y, say) is not dropped.
        let mut off = j;
        off[(V, Y)] = -3e4;
        // So is one at any other structural zero.
        let mut poked = vec![bad, off];
        for (r, c) in (0..6).flat_map(|r| (0..6).map(move |c| (r, c))) {
            if !JAC_PATTERN[r][c] {
                let mut p = j;
                p[(r, c)] = 0.1 * ig;
                poked.push(p);
            }
        }
        assert_eq!(poked.len(), 18);
        for jj in poked {
            let f = <RigLu as Factor<6>>::factor(&jj, ig).unwrap();
            assert!(!f.is_structured());
            let w = Jac::identity() * ig - jj;
            let b = State::new(1e-3, 1e-2, 1e3, -2e3, 5e2, 1e2);
            let d = State::new(0.5, 0.1, 7e5, 7e5, 7e5, 7e5);
            let be = backward_error(&w, &f.solve(b), &b, &d);
            assert!(be < 1e-13, "{be:e}");
        }
        assert!(<RigLu as Factor<6>>::factor(&j, ig)
            .unwrap()
            .is_structured());
        // Not finite: no factorisation at all.
        let mut nan = j;
        nan[(PH1, PH1)] = f64::NAN;
        assert!(<RigLu as Factor<6>>::factor(&nan, ig).is_none());
    }
}
