//! What a fit hands on: FIT.json's types, its reader and writer, and the text report.

pub mod design_view;
pub mod json;
pub mod outcome;
pub mod report;
