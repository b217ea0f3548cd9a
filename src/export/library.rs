//! The binary an FMU carries (`export fmu --library`), checked before it is packed.
//!
//! An importer (FMPy, Simulink, Dymola) loads `binaries/linux64/<id>.so` with `dlopen`
//! and resolves every FMI 2.0 common and co-simulation function by name; one missing
//! symbol fails the load, far from the command that packed it. So the file is read by the
//! same rules as every input ([`crate::input_file`]: a regular file of bounded size), and
//! must be an x86-64 ELF shared object whose dynamic symbol table exports every function
//! of [`FMI2_CO_SIMULATION`]. A text file, an executable or a library of another
//! platform is refused with one line naming the file and what is wrong.

use crate::error::InputError;
use object::{Architecture, BinaryFormat, NameOrOrdinal, Object, ObjectKind};
use std::path::Path;

/// The functions an FMI 2.0 co-simulation binary exports (the standard's common and
/// co-simulation interface, which FMPy resolves on load). The FMU library (`fmu/`)
/// defines each of them (`tests/cli_export.rs` holds its source to this list).
pub const FMI2_CO_SIMULATION: [&str; 34] = [
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2GetInteger",
    "fmi2GetBoolean",
    "fmi2GetString",
    "fmi2SetReal",
    "fmi2SetInteger",
    "fmi2SetBoolean",
    "fmi2SetString",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
];

/// Why `bytes` cannot be an FMU's linux64 binary (`None`: it can).
pub fn unfit_binary(bytes: &[u8]) -> Option<String> {
    let file = match object::File::parse(bytes) {
        Ok(f) => f,
        Err(_) => return Some("not an ELF shared object (no ELF header)".into()),
    };
    if file.format() != BinaryFormat::Elf {
        return Some("not an ELF shared object".into());
    }
    if file.kind() != ObjectKind::Dynamic {
        return Some(format!(
            "an ELF file of kind {:?}, not a shared object (build the FMU library as a cdylib)",
            file.kind()
        ));
    }
    if file.architecture() != Architecture::X86_64 {
        return Some(format!(
            "an ELF shared object for {:?}; the FMU's binaries/linux64 needs x86-64",
            file.architecture()
        ));
    }
    let exported: Result<std::collections::HashSet<Vec<u8>>, _> = file.exports().and_then(|list| {
        list.filter_map(|e| match e {
            Ok(e) => match e.name() {
                NameOrOrdinal::Name(n) => Some(Ok(n.to_vec())),
                NameOrOrdinal::Ordinal(_) => None,
            },
            Err(e) => Some(Err(e)),
        })
        .collect()
    });
    let exported = match exported {
        Ok(set) => set,
        Err(e) => return Some(format!("a damaged ELF file (its symbols: {e})")),
    };
    let missing: Vec<&str> = FMI2_CO_SIMULATION
        .iter()
        .copied()
        .filter(|f| !exported.contains(f.as_bytes()))
        .collect();
    match missing.as_slice() {
        [] => None,
        [first, ..] => Some(format!(
            "a shared object that does not export {} of the {} FMI 2.0 co-simulation functions (first: {first}); an importer would fail to load it",
            missing.len(),
            FMI2_CO_SIMULATION.len()
        )),
    }
}

/// The FMU binary at `path`, read as an input and checked (see the module docs); `flag`
/// names where it came from in the message.
pub fn read_fmu_binary(path: &Path, flag: &str) -> Result<Vec<u8>, InputError> {
    let bytes = crate::input_file::read_bytes(path)
        .map_err(|e| InputError::new(format!("{flag} {}: {e}", path.display())))?;
    match unfit_binary(&bytes) {
        None => Ok(bytes),
        Some(why) => Err(InputError::new(format!("{flag} {}: {why}", path.display()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_and_foreign_files_are_not_fmu_binaries() {
        assert!(unfit_binary(b"root:x:0:0:root:/root:/bin/bash\n")
            .unwrap()
            .contains("not an ELF"));
        assert!(unfit_binary(&[]).unwrap().contains("not an ELF"));
        // This test executable is an x86-64 ELF file (a PIE is of the shared-object
        // type), but it exports no FMI function.
        let me = std::fs::read(std::env::current_exe().unwrap()).unwrap();
        let why = unfit_binary(&me).unwrap();
        assert!(
            why.contains("not a shared object") || why.contains("does not export 34"),
            "{why}"
        );
    }

    #[test]
    fn the_list_has_no_repeats() {
        let set: std::collections::HashSet<_> = FMI2_CO_SIMULATION.iter().collect();
        assert_eq!(set.len(), FMI2_CO_SIMULATION.len());
    }
}
