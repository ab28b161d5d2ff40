//! `attune render`: one frame to a file, the same picture the stream would send: a sampled state
//! of an environment, or a learned calibrated feature as a point cloud in one context.

use crate::cli::states::parse_env;
use crate::cli::write_atomically;
use anyhow::{Context, bail};
use attune_learn::CalibratedFeature;
use attune_render::{Camera, CameraPreset, Renderer};
use attune_sim::{ContextElement, Environment, StateSampler, StateSet, visualisation_set};
use attune_view as view;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `attune render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Environment: block, cup or utensil.
    #[arg(long, value_parser = parse_env)]
    pub env: Environment,
    /// Index of the state in the seeded state set (row I of `attune states --env E --seed S`).
    #[arg(long, default_value_t = 0, conflicts_with = "model")]
    pub state_index: u64,
    /// Seed of the state set (states) or of the poses a model is shown over (--model).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A calibrated feature saved as JSON (e.g. docs/results/perfect/models/*.json, or a model
    /// from a study export): draws it as a point cloud of end-effector positions.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The context the model is shown in, ELEMENT=VALUE with VALUE in 0..1 (e.g. heat=1).
    #[arg(long, value_parser = parse_context, requires = "model")]
    pub context: Option<(ContextElement, f32)>,
    /// Poses the model is evaluated on.
    #[arg(long, default_value_t = 8000, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub points: u64,
    /// Camera preset: front, side or top.
    #[arg(long, default_value = "front")]
    pub camera: CameraPreset,
    /// Override the preset's yaw (degrees about z; 0 looks from -y, 90 from +x).
    #[arg(long, allow_negative_numbers = true)]
    pub yaw: Option<f32>,
    /// Override the preset's pitch (degrees above the horizontal, up to 89).
    #[arg(long, allow_negative_numbers = true)]
    pub pitch: Option<f32>,
    /// Override the preset's distance from the target (m).
    #[arg(long)]
    pub distance: Option<f32>,
    /// Image width (px).
    #[arg(long, default_value_t = 960, value_parser = clap::value_parser!(u32).range(16..=4096))]
    pub width: u32,
    /// Image height (px).
    #[arg(long, default_value_t = 540, value_parser = clap::value_parser!(u32).range(16..=4096))]
    pub height: u32,
    /// Output file: .png or .jpg.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_context(s: &str) -> Result<(ContextElement, f32), String> {
    let (name, value) = s.split_once('=').ok_or("expected ELEMENT=VALUE, e.g. heat=1")?;
    let element = [ContextElement::Heat, ContextElement::Weight, ContextElement::Fullness, ContextElement::Sharpness]
        .into_iter()
        .find(|e| e.name() == name)
        .ok_or_else(|| format!("`{name}` is not a context element (heat, weight, fullness, sharpness)"))?;
    let value: f32 = value.parse().map_err(|_| format!("`{value}` is not a number"))?;
    if !(0.0..=1.0).contains(&value) {
        return Err(format!("{value} is outside 0..1"));
    }
    Ok((element, value))
}

pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    let camera = a.camera.camera();
    let camera = Camera {
        yaw: a.yaw.unwrap_or(camera.yaw),
        pitch: a.pitch.unwrap_or(camera.pitch),
        distance: a.distance.unwrap_or(camera.distance),
        ..camera
    }
    .clamped();
    let jpeg = match a.out.extension().and_then(|e| e.to_str()) {
        Some("png") => false,
        Some("jpg" | "jpeg") => true,
        _ => bail!("--out: {} must end in .png or .jpg", a.out.display()),
    };
    let frame = match &a.model {
        None => {
            let s = StateSampler::new(a.env).sample(a.seed, a.state_index)?;
            view::state_frame(a.env, &s, &[])
        }
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
            let model = CalibratedFeature::from_json(&text)
                .with_context(|| format!("{} is not a calibrated feature", path.display()))?;
            let (element, value) = a.context.context("--context ELEMENT=VALUE is needed with --model")?;
            let set = StateSet::sample(a.env, a.points as usize, a.seed, super::default_threads(), |_| {})?;
            let states = visualisation_set(a.env, &set.states, element, value as f64).with_context(|| {
                format!("--context: `{}` is not a context of the {} environment", element.name(), a.env)
            })?;
            let values = model.evaluate(&states);
            let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            view::feature_frame(a.env, &states, &values, (element, value), &name, &[])
        }
    };
    let renderer = Renderer::new()?;
    let image = renderer.render(&frame, &camera, a.width, a.height)?;
    let bytes = if jpeg { image.to_jpeg(90)? } else { image.to_png()? };
    write_atomically(&a.out, &bytes)?;
    eprintln!("wrote {} ({}x{}, {})", a.out.display(), a.width, a.height, renderer.adapter_info());
    Ok(())
}
