//! The burn backend as a run-time choice (`--device flex|ndarray`).
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

/// CPU backends this project supports.
///
/// The default is [`Backend::Flex`], chosen by measurement with `bench_backends` (see the
/// README's benchmark table); ndarray is the backend the project was specified with and
/// stays supported.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// burn-flex: pure-Rust CPU.
    #[default]
    Flex,
    /// burn-ndarray (deprecated upstream in favour of flex).
    Ndarray,
}

impl Backend {
    /// The plain (inference) device.
    pub fn device(self) -> Device {
        match self {
            Backend::Flex => Device::flex(),
            #[allow(deprecated)]
            Backend::Ndarray => Device::ndarray(),
        }
    }
    /// The device with gradients recorded (for learners).
    pub fn autodiff(self) -> Device {
        self.device().autodiff()
    }
    /// Lower-case name, as on the CLI.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Flex => "flex",
            Backend::Ndarray => "ndarray",
        }
    }
}
