//! What a participant does on a query screen before answering (showing a state, turning the
//! view, the stream's state), as the page logs it and sends with the answer: typed here so that
//! the server takes only what the page can log, refuses anything else with the field named, and
//! stores what the analyst will read.

use attune_sim::Answer;
use serde::{Deserialize, Serialize};

/// One thing done on a query screen. `t_ms` counts from the screen being drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum InteractionEvent {
    /// A state shown.
    Show {
        /// Which: 1 or 2.
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 2))]
        which: u8,
        /// How it was asked for.
        via: Via,
        /// When (ms from the screen being drawn).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_ms: Option<i64>,
    },
    /// A state's picture first on screen.
    Seen {
        /// Which: 1 or 2.
        #[cfg_attr(feature = "openapi", schema(minimum = 1, maximum = 2))]
        which: u8,
        /// When.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_ms: Option<i64>,
    },
    /// The answer given.
    Answer {
        /// The answer.
        answer: Answer,
        /// How it was given.
        via: Via,
        /// When.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_ms: Option<i64>,
    },
    /// The render stream's state changed.
    Stream {
        /// To what.
        status: StreamStatus,
        /// When.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_ms: Option<i64>,
    },
    /// A named camera picked.
    Preset {
        /// Which.
        preset: ViewPreset,
        /// When.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_ms: Option<i64>,
    },
    /// The view turned or zoomed by hand, where it ended.
    Camera {
        /// How.
        how: CameraMove,
        /// Degrees about world z.
        yaw: f64,
        /// Degrees above the horizontal.
        pitch: f64,
        /// Metres from the target.
        distance: f64,
        /// When.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        t_ms: Option<i64>,
    },
}

/// How a state was shown or an answer given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum Via {
    /// Its button.
    Button,
    /// The switch button.
    ToggleButton,
    /// Its key.
    Key,
    /// The screen's first state, shown when it was drawn.
    Start,
}

/// The render stream's state, as the page shows it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum StreamStatus {
    /// Connecting.
    Connecting,
    /// Frames arrive.
    Live,
    /// Lost, connecting again.
    Reconnecting,
    /// No frames to be had.
    Unavailable,
    /// The server refused a view (its message is the stream's, not logged).
    Error,
}

/// A named camera of a view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum ViewPreset {
    /// Over the robot's shoulder.
    Front,
    /// From the side.
    Side,
    /// From above.
    Top,
}

/// How the view was moved by hand.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum CameraMove {
    /// Dragged.
    Drag,
    /// The wheel or a pinch.
    Wheel,
    /// The arrow keys.
    Key,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pages_events_read_and_write_back_as_sent() {
        let sent = r#"[{"kind":"show","which":2,"via":"toggle-button","t_ms":812},{"kind":"seen","which":2,"t_ms":900},{"kind":"stream","status":"live","t_ms":3},{"kind":"preset","preset":"top","t_ms":1200},{"kind":"camera","how":"drag","yaw":33.333333333333336,"pitch":12,"distance":1.8,"t_ms":1500},{"kind":"answer","answer":"state2","via":"key","t_ms":2100}]"#;
        let events: Vec<InteractionEvent> = serde_json::from_str(sent).unwrap();
        assert_eq!(events.len(), 6);
        // Field order as the page sends it, a browser's double kept to its last digit; a whole
        // number reads back with its `.0`.
        assert_eq!(serde_json::to_string(&events).unwrap(), sent.replace(":12,", ":12.0,"));
    }

    #[test]
    fn anything_else_is_refused_with_what_is_wrong() {
        let no = |text: &str| serde_json::from_str::<InteractionEvent>(text).unwrap_err().to_string();
        assert!(no(r#"{"kind":"switch","at_ms":120}"#).contains("unknown variant `switch`"));
        assert!(no(r#"{"kind":"show","which":1,"via":"mind","t_ms":1}"#).contains("unknown variant `mind`"));
        assert!(no(r#"{"kind":"seen","which":1,"extra":true}"#).contains("unknown field `extra`"));
        assert!(no(r#"{"kind":"camera","how":"drag","yaw":1,"pitch":2}"#).contains("missing field `distance`"));
    }
}
