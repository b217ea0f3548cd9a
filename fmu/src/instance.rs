//! One FMU instance: parameters, inputs, the plant, and the FMI state machine's checks.

use pneuhyd::export::fmu::{
    read_model_toml, rig_param, OUTPUTS, VR_CHAMBERS, VR_OIL_TEMP, VR_U, VR_VALVE, VR_Y0,
};
use pneuhyd::model::{Chambers, Model, State};
use pneuhyd::params::Rig;
use pneuhyd::plant::Plant;
use pneuhyd::simulate::{SimOptions, Start, DEFAULT_RTOL};
use std::ffi::CString;

/// Where an instance is in FMI's life cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// After instantiation: parameters may be set.
    Instantiated,
    /// Between enter and exit of initialization mode: parameters and inputs may be set.
    Initializing,
    /// Stepping.
    Stepping,
    /// After a failed step or `fmi2Terminate`.
    Done,
}

/// Everything an FMU state snapshot must restore.
#[derive(Debug, Clone)]
pub struct Instance {
    pub rig: Rig,
    /// The oil's temperature, °C: the plant runs on `rig` with `c_eta` and `e_oil` moved
    /// to it ([`pneuhyd::thermal::at_oil_temp`]).
    pub oil_temp_c: f64,
    pub y0: f64,
    pub chambers: Chambers,
    pub valve: i8,
    pub u: f64,
    pub du: f64,
    pub rtol: f64,
    pub t_start: f64,
    pub plant: Option<Plant>,
    pub phase: Phase,
    /// Keeps the string returned by `fmi2GetString` alive until the next call.
    pub string_out: CString,
}

impl Instance {
    /// An instance from the text of `resources/model.toml`.
    pub fn from_model_toml(text: &str) -> Result<Instance, String> {
        let (rig, start) = read_model_toml(text).map_err(|e| e.to_string())?;
        Ok(Instance {
            rig,
            oil_temp_c: pneuhyd::thermal::T_REF_C,
            y0: start.y0,
            chambers: start.chambers,
            valve: start.valve,
            u: 0.0,
            du: 0.0,
            rtol: DEFAULT_RTOL,
            t_start: 0.0,
            plant: None,
            phase: Phase::Instantiated,
            string_out: CString::default(),
        })
    }

    /// The rig the plant runs on: the parameters at the oil's temperature.
    fn running_rig(&self) -> Rig {
        pneuhyd::thermal::at_oil_temp(&self.rig, self.oil_temp_c)
    }

    fn start(&self) -> Start {
        Start::new(self.y0, self.valve).with_chambers(self.chambers)
    }

    /// The state now: the plant's once stepping, else the initial state of the current
    /// parameters (what initial unknowns report during initialization).
    pub fn state(&self) -> State {
        match &self.plant {
            Some(p) => *p.state(),
            None => Model::new(self.running_rig(), self.valve)
                .initial_state_with(self.y0, self.chambers),
        }
    }

    /// Leaves initialization: checks the parameters and starts the plant.
    pub fn exit_initialization(&mut self) -> Result<(), String> {
        let rig = self.running_rig();
        rig.validate().map_err(|e| e.to_string())?;
        if !(self.y0 >= 0.0 && self.y0 <= self.rig.stroke) {
            return Err(format!(
                "parameter 'y0' = {} lies outside the stroke [0, {}]",
                self.y0, self.rig.stroke
            ));
        }
        let opts = SimOptions {
            rtol: self.rtol,
            ..Default::default()
        };
        self.plant = Some(Plant::new(&rig, self.start(), &opts).map_err(|e| e.to_string())?);
        self.phase = Phase::Stepping;
        Ok(())
    }

    /// One communication step from `t` (FMU time) over `h`.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), String> {
        if self.phase != Phase::Stepping {
            return Err(
                "fmi2DoStep: not in step mode (call fmi2ExitInitializationMode first)".into(),
            );
        }
        if !(h > 0.0 && h.is_finite()) {
            return Err(format!("fmi2DoStep: communication step {h} must be > 0"));
        }
        let plant = self.plant.as_mut().expect("stepping has a plant");
        let now = self.t_start + plant.time();
        if (t - now).abs() > 1e-9 * now.abs().max(1.0) {
            return Err(format!(
                "fmi2DoStep: current communication point {t} is not the FMU's time {now}"
            ));
        }
        let target = plant.time() + h;
        plant.advance(target, self.u, self.du).map_err(|e| {
            self.phase = Phase::Done;
            format!("simulation failed: {e}")
        })?;
        Ok(())
    }

    /// A Real by value reference.
    pub fn get_real(&self, vr: u32) -> Result<f64, String> {
        if vr == VR_U {
            return Ok(self.u);
        }
        if vr == VR_Y0 {
            return Ok(self.y0);
        }
        if vr == VR_OIL_TEMP {
            return Ok(self.oil_temp_c);
        }
        if let Some(i) = OUTPUTS.iter().position(|o| o.1 == vr) {
            return Ok(self.state()[i]);
        }
        match rig_param(vr) {
            Some(p) => Ok(self.rig.get(p.name).expect("name from table")),
            None => Err(format!("no Real variable with value reference {vr}")),
        }
    }

    fn parameters_settable(&self, name: &str) -> Result<(), String> {
        match self.phase {
            Phase::Instantiated | Phase::Initializing => Ok(()),
            _ => Err(format!(
                "parameter '{name}' is fixed: it can be set only before fmi2ExitInitializationMode"
            )),
        }
    }

    /// Sets a Real by value reference (the input `u` resets its derivative to 0: a
    /// master that gives no derivative holds the input over the step).
    pub fn set_real(&mut self, vr: u32, value: f64) -> Result<(), String> {
        if vr == VR_U {
            if !value.is_finite() {
                return Err(format!("input 'u' = {value}: must be a finite number"));
            }
            self.u = value;
            self.du = 0.0;
            return Ok(());
        }
        if vr == VR_Y0 {
            self.parameters_settable("y0")?;
            self.y0 = value;
            return Ok(());
        }
        if vr == VR_OIL_TEMP {
            self.parameters_settable("oil_temp_c")?;
            pneuhyd::thermal::check_oil_temp(value)
                .map_err(|e| format!("parameter 'oil_temp_c': {e}"))?;
            self.oil_temp_c = value;
            return Ok(());
        }
        match rig_param(vr) {
            Some(p) => {
                self.parameters_settable(p.name)?;
                self.rig.set(p.name, value).map_err(|e| e.to_string())
            }
            None if OUTPUTS.iter().any(|o| o.1 == vr) => Err(format!(
                "value reference {vr} is an output: it cannot be set"
            )),
            None => Err(format!("no Real variable with value reference {vr}")),
        }
    }

    /// Sets the derivative of a Real input (order 1 only).
    pub fn set_input_derivative(&mut self, vr: u32, order: i32, value: f64) -> Result<(), String> {
        if vr != VR_U {
            return Err(format!("value reference {vr} is not a Real input"));
        }
        if order != 1 {
            return Err(format!(
                "input derivative of order {order}: only order 1 is supported (the opening is linear over a step)"
            ));
        }
        if !value.is_finite() {
            return Err(format!("input derivative of 'u' = {value}: must be finite"));
        }
        self.du = value;
        Ok(())
    }

    /// An Integer by value reference.
    pub fn get_integer(&self, vr: u32) -> Result<i32, String> {
        if vr == VR_VALVE {
            return Ok(self.valve as i32);
        }
        Err(format!("no Integer variable with value reference {vr}"))
    }

    /// Sets an Integer (the valve input: switching it while stepping switches the plant).
    pub fn set_integer(&mut self, vr: u32, value: i32) -> Result<(), String> {
        if vr != VR_VALVE {
            return Err(format!("no Integer variable with value reference {vr}"));
        }
        if value != 1 && value != -1 {
            return Err(format!(
                "input 'valve' = {value}: must be 1 (extend) or -1 (retract)"
            ));
        }
        self.valve = value as i8;
        if let Some(p) = self.plant.as_mut() {
            p.set_valve(self.valve);
        }
        Ok(())
    }

    /// A String by value reference.
    pub fn get_string(&mut self, vr: u32) -> Result<*const std::ffi::c_char, String> {
        if vr != VR_CHAMBERS {
            return Err(format!("no String variable with value reference {vr}"));
        }
        self.string_out = CString::new(self.chambers.name()).expect("no NUL in names");
        Ok(self.string_out.as_ptr())
    }

    /// Sets a String (the start of the chambers).
    pub fn set_string(&mut self, vr: u32, value: &str) -> Result<(), String> {
        if vr != VR_CHAMBERS {
            return Err(format!("no String variable with value reference {vr}"));
        }
        self.parameters_settable("chambers")?;
        self.chambers = Chambers::from_name(value).ok_or_else(|| {
            format!(
                "parameter 'chambers' = '{value}': not a start ({})",
                Chambers::ALL.map(Chambers::name).join(", ")
            )
        })?;
        Ok(())
    }
}
