//! Which kinds of device a study accepts. A protocol may leave out phones (a small screen makes
//! the 3-D comparison harder) or tablets; a participant on another device is told so before
//! consent, and nothing is stored for them.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A participant's kind of device, as their browser reports it (the page decides from the
/// screen and the main pointer; see `web/device.js`, `deviceClass`).
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Device {
    /// A desktop or a laptop: a mouse or a trackpad.
    Desktop,
    /// A touch screen whose shorter side is at least 600 CSS pixels.
    Tablet,
    /// A touch screen whose shorter side is under 600 CSS pixels.
    Phone,
}

impl Device {
    /// Every kind, the default of a protocol that does not say.
    pub const ALL: [Device; 3] = [Device::Desktop, Device::Tablet, Device::Phone];

    /// The protocol's and the API's name.
    pub fn name(self) -> &'static str {
        match self {
            Device::Desktop => "desktop",
            Device::Tablet => "tablet",
            Device::Phone => "phone",
        }
    }
}

impl fmt::Display for Device {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of [`Device::ALL`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a kind of device (use {names})", names = Device::ALL.map(Device::name).join(", "))]
pub struct UnknownDevice(pub String);

/// Why a protocol's list of devices was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DevicesError {
    /// A name that is not a device.
    #[error(transparent)]
    Unknown(#[from] UnknownDevice),
    /// An empty list: nobody could join.
    #[error("needs at least one of desktop, tablet, phone")]
    Empty,
}

impl FromStr for Device {
    type Err = UnknownDevice;
    fn from_str(s: &str) -> Result<Device, UnknownDevice> {
        Device::ALL.into_iter().find(|d| d.name() == s).ok_or_else(|| UnknownDevice(s.to_string()))
    }
}

/// The devices a study accepts: never empty, each once, in [`Device::ALL`]'s order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AcceptedDevices(Vec<Device>);

impl AcceptedDevices {
    /// Every device.
    pub fn all() -> AcceptedDevices {
        AcceptedDevices(Device::ALL.to_vec())
    }

    /// From a protocol's list of names.
    pub fn parse(names: &[String]) -> Result<AcceptedDevices, DevicesError> {
        let mut devices = names.iter().map(|n| n.parse()).collect::<Result<Vec<Device>, _>>()?;
        devices.sort();
        devices.dedup();
        if devices.is_empty() {
            return Err(DevicesError::Empty);
        }
        Ok(AcceptedDevices(devices))
    }

    /// Whether `device` may join.
    pub fn accepts(&self, device: Device) -> bool {
        self.0.contains(&device)
    }

    /// Whether every device may join (a join need not say which it is).
    pub fn accepts_all(&self) -> bool {
        self.0.len() == Device::ALL.len()
    }

    /// The accepted devices.
    pub fn devices(&self) -> &[Device] {
        &self.0
    }

    /// "a desktop or laptop computer, or a tablet": what to use instead, for the refusal page.
    pub fn in_words(&self) -> String {
        let words: Vec<&str> = self
            .0
            .iter()
            .map(|d| match d {
                Device::Desktop => "a desktop or laptop computer",
                Device::Tablet => "a tablet",
                Device::Phone => "a phone",
            })
            .collect();
        match words.as_slice() {
            [one] => one.to_string(),
            [rest @ .., last] => format!("{}, or {last}", rest.join(", ")),
            [] => String::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_protocols_device_list_is_validated_and_said_in_words() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let d = AcceptedDevices::parse(&names(&["tablet", "desktop", "desktop"])).unwrap();
        assert_eq!(d.devices(), &[Device::Desktop, Device::Tablet]);
        assert!(d.accepts(Device::Tablet) && !d.accepts(Device::Phone) && !d.accepts_all());
        assert_eq!(d.in_words(), "a desktop or laptop computer, or a tablet");
        assert_eq!(AcceptedDevices::parse(&names(&["desktop"])).unwrap().in_words(), "a desktop or laptop computer");
        assert!(AcceptedDevices::parse(&names(&["phone", "tablet", "desktop"])).unwrap().accepts_all());
        assert_eq!(AcceptedDevices::parse(&names(&["phone", "tablet", "desktop"])).unwrap(), AcceptedDevices::all());
        assert_eq!(AcceptedDevices::parse(&names(&[])).unwrap_err(), DevicesError::Empty);
        let watch = AcceptedDevices::parse(&names(&["watch"])).unwrap_err();
        assert_eq!(watch, DevicesError::Unknown(UnknownDevice("watch".into())));
        assert!(watch.to_string().contains("`watch` is not a kind of device (use desktop, tablet, phone)"));
    }
}
