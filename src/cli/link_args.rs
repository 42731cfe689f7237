//! The command-line choice of a receiver, shared by `record` and the console.

use clap::Args;

use crate::link::Connector;
use crate::link::devices::{self, DeviceKind};
use crate::link::serial::SerialConnector;
use crate::link::usb::{UsbConnector, UsbSelector};

/// `--port PATH` or `--usb [VID:PID[:SERIAL]]`.
#[derive(Debug, Args, Clone)]
pub struct LinkArgs {
    /// Serial port of a CDC-ACM receiver (or a pseudo-terminal).
    #[arg(long, env = "KNEEBENCH_PORT", conflicts_with = "usb")]
    pub port: Option<String>,
    /// A vendor-bulk receiver, optionally VID:PID[:SERIAL] in hex (default 1209:000a).
    #[arg(long, env = "KNEEBENCH_USB", num_args = 0..=1, default_missing_value = "")]
    pub usb: Option<String>,
}

/// Which receiver to use.
pub enum Choice {
    /// open this one
    Connector(Box<dyn Connector>),
    /// no receiver found: the caller decides (the console runs the simulator)
    None,
    /// several receivers: the user must choose
    Several(Vec<String>),
}

/// Asks on the terminal which of several receivers to use (before the dashboard
/// starts); `None` when stdin is not a terminal or the answer is not one of them.
pub fn ask(list: &[String]) -> Option<Box<dyn Connector>> {
    use std::io::{BufRead, IsTerminal, Write};
    if !std::io::stdin().is_terminal() {
        return None;
    }
    eprintln!("several receivers found:");
    for (i, p) in list.iter().enumerate() {
        eprintln!("  {}  {p}", i + 1);
    }
    eprint!("use which (1-{})? ", list.len());
    let _ = std::io::stderr().flush();
    let mut line = String::new();
    std::io::stdin().lock().read_line(&mut line).ok()?;
    let i: usize = line.trim().parse().ok()?;
    let path = list.get(i.checked_sub(1)?)?;
    Some(match path.strip_prefix("usb ") {
        Some(sel) => Box::new(UsbConnector {
            selector: sel.parse().ok()?,
        }),
        None => Box::new(SerialConnector { path: path.clone() }),
    })
}

impl LinkArgs {
    /// The connector the arguments name, or the only receiver present.
    pub fn choose(&self) -> anyhow::Result<Choice> {
        if let Some(p) = &self.port {
            return Ok(Choice::Connector(Box::new(SerialConnector {
                path: p.clone(),
            })));
        }
        if let Some(u) = &self.usb {
            let selector: UsbSelector = u.parse().map_err(anyhow::Error::msg)?;
            return Ok(Choice::Connector(Box::new(UsbConnector { selector })));
        }
        let found = devices::scan();
        let rx = devices::receivers(&found);
        Ok(match rx.as_slice() {
            [] => Choice::None,
            [one] => match one.kind {
                DeviceKind::ReceiverUsb => Choice::Connector(Box::new(UsbConnector {
                    selector: UsbSelector {
                        serial: one.serial.clone(),
                        ..UsbSelector::default()
                    },
                })),
                _ => Choice::Connector(Box::new(SerialConnector {
                    path: one.path.clone(),
                })),
            },
            many => Choice::Several(many.iter().map(|d| d.path.clone()).collect()),
        })
    }
}
