//! The FMI 2.0 C functions (common and co-simulation). Each checks its pointers, runs
//! the instance's method inside `catch_unwind` (a panic must not cross the C boundary:
//! it becomes `fmi2Fatal`), and reports errors through the importer's logger.

use crate::instance::{Instance, Phase};
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// `fmi2Status`.
pub type Fmi2Status = c_int;
const OK: Fmi2Status = 0;
const ERROR: Fmi2Status = 3;
const FATAL: Fmi2Status = 4;

/// `fmi2CallbackLogger` (variadic in C; called here with a format that needs no arguments).
pub type Fmi2Logger =
    unsafe extern "C" fn(*mut c_void, *const c_char, Fmi2Status, *const c_char, *const c_char, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct Fmi2CallbackFunctions {
    pub logger: Option<Fmi2Logger>,
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub step_finished: Option<unsafe extern "C" fn(*mut c_void, Fmi2Status)>,
    pub component_environment: *mut c_void,
}

/// What `fmi2Component` points to.
struct Component {
    name: CString,
    logger: Option<Fmi2Logger>,
    env: *mut c_void,
    logging: bool,
    model_text: String,
    inst: Instance,
}

impl Component {
    fn log(&self, status: Fmi2Status, category: &str, msg: &str) {
        if status == OK && !self.logging {
            return;
        }
        if let Some(logger) = self.logger {
            let cat = CString::new(category).unwrap_or_default();
            // The message is the format itself, '%' escaped and no arguments: loggers
            // written in languages without C varargs (FMPy's ctypes callback) print the
            // format they get, and a C logger prints the message.
            let fmt = CString::new(msg.replace('\0', " ").replace('%', "%%")).unwrap_or_default();
            // SAFETY: the importer's logger, called as FMI specifies with a format that
            // has no conversions left.
            unsafe {
                logger(
                    self.env,
                    self.name.as_ptr(),
                    status,
                    cat.as_ptr(),
                    fmt.as_ptr(),
                )
            };
        }
    }
}

/// Runs `f` on the component behind `c`; an `Err` is logged and becomes `fmi2Error`, a
/// panic `fmi2Fatal`.
fn with(
    c: *mut c_void,
    what: &str,
    f: impl FnOnce(&mut Component) -> Result<(), String>,
) -> Fmi2Status {
    if c.is_null() {
        return ERROR;
    }
    // SAFETY: a non-null fmi2Component is a Box<Component> from fmi2Instantiate.
    let comp = unsafe { &mut *(c as *mut Component) };
    match catch_unwind(AssertUnwindSafe(|| f(comp))) {
        Ok(Ok(())) => OK,
        Ok(Err(msg)) => {
            comp.log(ERROR, "logStatusError", &format!("{what}: {msg}"));
            ERROR
        }
        Err(_) => {
            comp.log(
                FATAL,
                "logStatusFatal",
                &format!("{what}: internal error (panic)"),
            );
            comp.inst.phase = Phase::Done;
            FATAL
        }
    }
}

/// Pairs of value references and values from C arrays.
unsafe fn slices<'a, T>(
    vr: *const u32,
    n: usize,
    v: *const T,
) -> Result<(&'a [u32], &'a [T]), String> {
    if n == 0 {
        return Ok((&[], &[]));
    }
    if vr.is_null() || v.is_null() {
        return Err("null array".into());
    }
    Ok((
        std::slice::from_raw_parts(vr, n),
        std::slice::from_raw_parts(v, n),
    ))
}

unsafe fn slices_mut<'a, T>(
    vr: *const u32,
    n: usize,
    v: *mut T,
) -> Result<(&'a [u32], &'a mut [T]), String> {
    if n == 0 {
        return Ok((&[], &mut []));
    }
    if vr.is_null() || v.is_null() {
        return Err("null array".into());
    }
    Ok((
        std::slice::from_raw_parts(vr, n),
        std::slice::from_raw_parts_mut(v, n),
    ))
}

/// A `file:` URI (as FMI passes `fmuResourceLocation`) as a path.
fn uri_to_path(uri: &str) -> Result<std::path::PathBuf, String> {
    let rest = uri
        .strip_prefix("file://")
        .map(|r| r.strip_prefix("localhost").unwrap_or(r))
        .or_else(|| uri.strip_prefix("file:"))
        .ok_or_else(|| format!("resource location '{uri}' is not a file: URI"))?;
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).map_err(|e| e.to_string())?;
            out.push(u8::from_str_radix(hex, 16).map_err(|_| format!("bad escape in '{uri}'"))?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    Ok(std::path::PathBuf::from(
        String::from_utf8(out).map_err(|e| e.to_string())?,
    ))
}

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

/// # Safety
/// FMI 2.0: the arguments as the standard defines them.
#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const Fmi2CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> *mut c_void {
    let result = catch_unwind(|| {
        let (logger, env) = if functions.is_null() {
            (None, std::ptr::null_mut())
        } else {
            ((*functions).logger, (*functions).component_environment)
        };
        let name = if instance_name.is_null() {
            CString::default()
        } else {
            CStr::from_ptr(instance_name).to_owned()
        };
        let fail = |msg: String| {
            let c = Component {
                name: name.clone(),
                logger,
                env,
                logging: true,
                model_text: String::new(),
                inst: Instance::from_model_toml(
                    "[start]\ny0 = 0\nvalve = 1\nchambers = \"settled\"\n",
                )
                .expect("fixed text"),
            };
            c.log(ERROR, "logStatusError", &format!("fmi2Instantiate: {msg}"));
            std::ptr::null_mut::<c_void>()
        };
        if fmu_type != 1 {
            return fail(
                "this FMU supports co-simulation only (fmuType = fmi2CoSimulation)".into(),
            );
        }
        let expected = pneuhyd::export::fmu::guid();
        let given = if guid.is_null() {
            String::new()
        } else {
            CStr::from_ptr(guid).to_string_lossy().into_owned()
        };
        if given != expected {
            return fail(format!(
                "GUID {given} is not this binary's {expected} (modelDescription.xml and binary from different pneuhyd builds)"
            ));
        }
        if resource_location.is_null() {
            return fail("no resource location".into());
        }
        let loc = CStr::from_ptr(resource_location)
            .to_string_lossy()
            .into_owned();
        let path = match uri_to_path(&loc) {
            Ok(p) => p.join("model.toml"),
            Err(e) => return fail(e),
        };
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) => return fail(format!("{}: {e}", path.display())),
        };
        let inst = match Instance::from_model_toml(&text) {
            Ok(i) => i,
            Err(e) => return fail(format!("{}: {e}", path.display())),
        };
        Box::into_raw(Box::new(Component {
            name,
            logger,
            env,
            logging: logging_on != 0,
            model_text: text,
            inst,
        })) as *mut c_void
    });
    result.unwrap_or(std::ptr::null_mut())
}

/// # Safety
/// `c` from `fmi2Instantiate`, not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
    if !c.is_null() {
        drop(Box::from_raw(c as *mut Component));
    }
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: *mut c_void,
    logging_on: c_int,
    _n: usize,
    _categories: *const *const c_char,
) -> Fmi2Status {
    with(c, "fmi2SetDebugLogging", |comp| {
        comp.logging = logging_on != 0;
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: *mut c_void,
    tolerance_defined: c_int,
    tolerance: f64,
    start_time: f64,
    _stop_time_defined: c_int,
    _stop_time: f64,
) -> Fmi2Status {
    with(c, "fmi2SetupExperiment", |comp| {
        if comp.inst.phase != Phase::Instantiated {
            return Err("only allowed after fmi2Instantiate".into());
        }
        if tolerance_defined != 0 {
            if !(tolerance > 0.0 && tolerance < 0.1) {
                return Err(format!("tolerance {tolerance} must lie in (0, 0.1)"));
            }
            comp.inst.rtol = tolerance;
        }
        if !start_time.is_finite() {
            return Err(format!("start time {start_time} is not finite"));
        }
        comp.inst.t_start = start_time;
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2EnterInitializationMode", |comp| {
        if comp.inst.phase != Phase::Instantiated {
            return Err("only allowed after fmi2Instantiate or fmi2Reset".into());
        }
        comp.inst.phase = Phase::Initializing;
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2ExitInitializationMode", |comp| {
        if comp.inst.phase != Phase::Initializing {
            return Err("not in initialization mode".into());
        }
        comp.inst.exit_initialization()
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2Terminate", |comp| {
        comp.inst.phase = Phase::Done;
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: *mut c_void) -> Fmi2Status {
    with(c, "fmi2Reset", |comp| {
        comp.inst = Instance::from_model_toml(&comp.model_text)?;
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    value: *mut f64,
) -> Fmi2Status {
    with(c, "fmi2GetReal", |comp| {
        let (vr, value) = slices_mut(vr, n, value)?;
        for (r, v) in vr.iter().zip(value.iter_mut()) {
            *v = comp.inst.get_real(*r)?;
        }
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    value: *mut c_int,
) -> Fmi2Status {
    with(c, "fmi2GetInteger", |comp| {
        let (vr, value) = slices_mut(vr, n, value)?;
        for (r, v) in vr.iter().zip(value.iter_mut()) {
            *v = comp.inst.get_integer(*r)?;
        }
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: *mut c_void,
    _vr: *const u32,
    n: usize,
    _value: *mut c_int,
) -> Fmi2Status {
    with(c, "fmi2GetBoolean", |_| {
        if n == 0 {
            Ok(())
        } else {
            Err("this FMU has no Boolean variables".into())
        }
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    value: *mut *const c_char,
) -> Fmi2Status {
    with(c, "fmi2GetString", |comp| {
        let (vr, value) = slices_mut(vr, n, value)?;
        for (r, v) in vr.iter().zip(value.iter_mut()) {
            *v = comp.inst.get_string(*r)?;
        }
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    value: *const f64,
) -> Fmi2Status {
    with(c, "fmi2SetReal", |comp| {
        let (vr, value) = slices(vr, n, value)?;
        for (r, v) in vr.iter().zip(value) {
            comp.inst.set_real(*r, *v)?;
        }
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    value: *const c_int,
) -> Fmi2Status {
    with(c, "fmi2SetInteger", |comp| {
        let (vr, value) = slices(vr, n, value)?;
        for (r, v) in vr.iter().zip(value) {
            comp.inst.set_integer(*r, *v)?;
        }
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: *mut c_void,
    _vr: *const u32,
    n: usize,
    _value: *const c_int,
) -> Fmi2Status {
    with(c, "fmi2SetBoolean", |_| {
        if n == 0 {
            Ok(())
        } else {
            Err("this FMU has no Boolean variables".into())
        }
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    value: *const *const c_char,
) -> Fmi2Status {
    with(c, "fmi2SetString", |comp| {
        let (vr, value) = slices(vr, n, value)?;
        for (r, v) in vr.iter().zip(value) {
            if v.is_null() {
                return Err("null string".into());
            }
            let s = CStr::from_ptr(*v).to_string_lossy().into_owned();
            comp.inst.set_string(*r, &s)?;
        }
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments; `state` receives a pointer that `fmi2FreeFMUstate` frees.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: *mut c_void, state: *mut *mut c_void) -> Fmi2Status {
    with(c, "fmi2GetFMUstate", |comp| {
        if state.is_null() {
            return Err("null state pointer".into());
        }
        if (*state).is_null() {
            *state = Box::into_raw(Box::new(comp.inst.clone())) as *mut c_void;
        } else {
            *(*state as *mut Instance) = comp.inst.clone();
        }
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments; `state` from `fmi2GetFMUstate`.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: *mut c_void, state: *mut c_void) -> Fmi2Status {
    with(c, "fmi2SetFMUstate", |comp| {
        if state.is_null() {
            return Err("null state".into());
        }
        comp.inst = (*(state as *mut Instance)).clone();
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments; `state` from `fmi2GetFMUstate`.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: *mut c_void, state: *mut *mut c_void) -> Fmi2Status {
    with(c, "fmi2FreeFMUstate", |_| {
        if !state.is_null() && !(*state).is_null() {
            drop(Box::from_raw(*state as *mut Instance));
            *state = std::ptr::null_mut();
        }
        Ok(())
    })
}

fn unsupported(c: *mut c_void, what: &str, why: &str) -> Fmi2Status {
    with(c, what, |_| Err(format!("not supported: {why}")))
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: *mut c_void,
    _s: *mut c_void,
    _size: *mut usize,
) -> Fmi2Status {
    unsupported(
        c,
        "fmi2SerializedFMUstateSize",
        "canSerializeFMUstate is false",
    )
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: *mut c_void,
    _s: *mut c_void,
    _b: *mut u8,
    _n: usize,
) -> Fmi2Status {
    unsupported(c, "fmi2SerializeFMUstate", "canSerializeFMUstate is false")
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: *mut c_void,
    _b: *const u8,
    _n: usize,
    _s: *mut *mut c_void,
) -> Fmi2Status {
    unsupported(
        c,
        "fmi2DeSerializeFMUstate",
        "canSerializeFMUstate is false",
    )
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: *mut c_void,
    _vu: *const u32,
    _nu: usize,
    _vk: *const u32,
    _nk: usize,
    _dk: *const f64,
    _du: *mut f64,
) -> Fmi2Status {
    unsupported(
        c,
        "fmi2GetDirectionalDerivative",
        "providesDirectionalDerivative is false",
    )
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    order: *const c_int,
    value: *const f64,
) -> Fmi2Status {
    with(c, "fmi2SetRealInputDerivatives", |comp| {
        let (vr, value) = slices(vr, n, value)?;
        let (_, order) = slices(vr.as_ptr(), n, order)?;
        for ((r, o), v) in vr.iter().zip(order).zip(value) {
            comp.inst.set_input_derivative(*r, *o, *v)?;
        }
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: *mut c_void,
    _vr: *const u32,
    _n: usize,
    _order: *const c_int,
    _value: *mut f64,
) -> Fmi2Status {
    unsupported(
        c,
        "fmi2GetRealOutputDerivatives",
        "maxOutputDerivativeOrder is 0",
    )
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: *mut c_void,
    t: f64,
    h: f64,
    _no_set_prior: c_int,
) -> Fmi2Status {
    with(c, "fmi2DoStep", |comp| comp.inst.do_step(t, h))
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: *mut c_void) -> Fmi2Status {
    unsupported(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending")
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(
    c: *mut c_void,
    _kind: c_int,
    _value: *mut Fmi2Status,
) -> Fmi2Status {
    unsupported(c, "fmi2GetStatus", "fmi2DoStep is synchronous")
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: *mut c_void,
    kind: c_int,
    value: *mut f64,
) -> Fmi2Status {
    with(c, "fmi2GetRealStatus", |comp| {
        // fmi2LastSuccessfulTime = 2.
        if kind != 2 || value.is_null() {
            return Err("only fmi2LastSuccessfulTime is available".into());
        }
        *value = comp.inst.t_start + comp.inst.plant.as_ref().map_or(0.0, |p| p.time());
        Ok(())
    })
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: *mut c_void,
    _kind: c_int,
    _value: *mut c_int,
) -> Fmi2Status {
    unsupported(c, "fmi2GetIntegerStatus", "no integer status")
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: *mut c_void,
    _kind: c_int,
    _value: *mut c_int,
) -> Fmi2Status {
    unsupported(
        c,
        "fmi2GetBooleanStatus",
        "fmi2DoStep never terminates the simulation on its own",
    )
}

/// # Safety
/// FMI 2.0 arguments.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: *mut c_void,
    _kind: c_int,
    _value: *mut *const c_char,
) -> Fmi2Status {
    unsupported(c, "fmi2GetStringStatus", "fmi2DoStep is synchronous")
}
