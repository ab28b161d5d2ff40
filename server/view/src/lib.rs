//! What a participant or a researcher looks at, as the renderer's primitives: the tabletop scene,
//! the Jaco arm posed by forward kinematics with what it holds, and learned features as point
//! clouds of end-effector positions.
//!
//! The geometry is the collision model's ([`Scene::TABLETOP`], [`CollisionWorld::link_capsules`],
//! the held objects' sizes), so what a participant sees touching is what the sampler calls a
//! collision. The context is drawn too: the stove glows with its heat, the block darkens with its
//! weight, the cup fills with its fullness, the utensil's blade narrows to a point with its
//! sharpness.

use attune_render::{Frame, Legend, PointCloud, Shape};
use attune_sim::{
    BLOCK_HALF, Block, CUP_HEIGHT, CUP_RADIUS, CollisionWorld, ContextElement, Environment, HeldObject, Jaco,
    LINK_RADII, Mat3, SampledState, Scene, SceneObject, TABLE_TOP_Z, UTENSIL_BACK, UTENSIL_RADIUS, UTENSIL_TIP, Vec3,
};

const TABLE: [f32; 3] = [0.55, 0.42, 0.28];
const LAPTOP: [f32; 3] = [0.10, 0.10, 0.11];
const SCREEN: [f32; 3] = [0.12, 0.25, 0.55];
const STOVE: [f32; 3] = [0.16, 0.16, 0.17];
const SHIRT: [f32; 3] = [0.10, 0.30, 0.45];
const SKIN: [f32; 3] = [0.80, 0.55, 0.40];
const MOUNT: [f32; 3] = [0.35, 0.35, 0.37];
const LINK: [f32; 3] = [0.06, 0.06, 0.07];
const HAND: [f32; 3] = [0.30, 0.30, 0.33];

fn f(v: Vec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn lerp(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0);
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

fn block(b: &Block, color: [f32; 3]) -> Shape {
    Shape::Box {
        center: f(b.center),
        half_extents: f(b.half_extents),
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        color,
    }
}

/// The value of a context element in a state's context pair (0 when the environment lacks it).
fn context_value(env: Environment, context: [f32; 2], element: ContextElement) -> f32 {
    env.context_index(element).map(|k| context[k]).unwrap_or(0.0)
}

/// The fixed scene (table, laptop, stove glowing with `heat`, human, the robot's mount), less the
/// objects a round hides.
pub fn scene_shapes(heat: f32, hidden: &[SceneObject]) -> Vec<Shape> {
    let s = Scene::TABLETOP;
    let mut out = vec![block(&s.table, TABLE)];
    if !hidden.contains(&SceneObject::Laptop) {
        out.extend([block(&s.laptop_base, LAPTOP), block(&s.laptop_screen, SCREEN)]);
    }
    if !hidden.contains(&SceneObject::Stove) {
        out.push(block(&s.stove_body, STOVE));
        // The hob: dull when cold, red-orange when hot, with a glow whose reach follows the heat.
        let top = s.stove_body.center.z + s.stove_body.half_extents.z;
        let hob = [s.stove.x as f32, s.stove.y as f32, top as f32];
        out.push(Shape::Cylinder {
            a: hob,
            b: [hob[0], hob[1], hob[2] + 0.006],
            radius: 0.10,
            color: lerp([0.05, 0.05, 0.05], [0.95, 0.25, 0.03], heat),
        });
        if heat > 0.0 {
            out.push(Shape::Glow {
                center: [hob[0], hob[1], hob[2] + 0.04],
                radius: 0.12 + 0.18 * heat,
                intensity: heat,
            });
        }
    }
    if !hidden.contains(&SceneObject::Human) {
        out.push(Shape::Capsule {
            a: f(s.human_body.a),
            b: f(s.human_body.b),
            radius: s.human_body.radius as f32,
            color: SHIRT,
        });
        out.push(Shape::Sphere { center: f(s.human_head.0), radius: s.human_head.1 as f32, color: SKIN });
    }
    out.push(Shape::Capsule { a: f(s.mount.a), b: f(s.mount.b), radius: s.mount.radius as f32, color: MOUNT });
    out
}

fn rotation_rows(m: &Mat3) -> [[f32; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| m.col(c)[r] as f32))
}

/// The arm and its held object for one sampled state.
pub fn arm_shapes(env: Environment, s: &SampledState) -> Vec<Shape> {
    let pose = Jaco::new().forward(&s.joints);
    let mut out: Vec<Shape> = CollisionWorld::link_capsules(&pose)
        .iter()
        .enumerate()
        .map(|(k, c)| Shape::Capsule {
            a: f(c.a),
            b: f(c.b),
            radius: LINK_RADII[k] as f32,
            color: if k + 1 == LINK_RADII.len() { HAND } else { LINK },
        })
        .collect();
    let ee = pose.end_effector().rotation;
    let x = ee.col(0);
    let grasp = pose.grasp.origin;
    let context = s.state.context;
    match env.held_object() {
        HeldObject::Block => {
            let weight = context_value(env, context, ContextElement::Weight);
            out.push(Shape::Box {
                center: f(grasp),
                half_extents: [BLOCK_HALF as f32; 3],
                rotation: rotation_rows(&ee),
                // light pine when light, dark iron when heavy
                color: lerp([0.85, 0.70, 0.45], [0.10, 0.10, 0.12], weight),
            });
        }
        HeldObject::Cup => {
            let fullness = context_value(env, context, ContextElement::Fullness);
            let half = x * (CUP_HEIGHT * 0.5);
            let bottom = grasp - half;
            out.push(Shape::Cylinder {
                a: f(bottom),
                b: f(grasp + half),
                radius: CUP_RADIUS as f32,
                color: [0.9, 0.9, 0.88],
            });
            if fullness > 0.0 {
                // The liquid shows through a slightly wider band so the fill level reads from any side.
                let level = bottom + x * (CUP_HEIGHT * 0.95 * fullness as f64);
                out.push(Shape::Cylinder {
                    a: f(bottom + x * 0.004),
                    b: f(level),
                    radius: CUP_RADIUS as f32 * 1.06,
                    color: [0.05, 0.25, 0.80],
                });
            }
        }
        HeldObject::Utensil => {
            let sharpness = context_value(env, context, ContextElement::Sharpness);
            let handle_end = grasp + x * 0.05;
            out.push(Shape::Capsule {
                a: f(grasp - x * UTENSIL_BACK),
                b: f(handle_end),
                radius: UTENSIL_RADIUS as f32,
                color: [0.25, 0.12, 0.05],
            });
            // The blade: broad and round-ended when blunt, narrow and pointed when sharp.
            let blade_len = UTENSIL_TIP - 0.05;
            let centre = handle_end + x * (blade_len * 0.5);
            let width = 0.022 * (1.0 - 0.75 * sharpness as f64);
            out.push(Shape::Box {
                center: f(centre),
                half_extents: [(blade_len * 0.5) as f32, width as f32, 0.003],
                rotation: rotation_rows(&ee),
                color: lerp([0.55, 0.55, 0.55], [0.85, 0.88, 0.92], sharpness),
            });
            let tip = grasp + x * UTENSIL_TIP;
            if sharpness < 0.99 {
                out.push(Shape::Sphere { center: f(tip), radius: (width * 1.1) as f32, color: [0.55, 0.55, 0.55] });
            } else {
                out.push(Shape::Sphere { center: f(tip), radius: 0.004, color: [0.85, 0.1, 0.1] });
            }
        }
    }
    out
}

/// One state of a query: the scene in the state's heat (less the `hidden` objects), the arm and
/// what it holds.
pub fn state_frame(env: Environment, s: &SampledState, hidden: &[SceneObject]) -> Frame {
    let heat = context_value(env, s.state.context, ContextElement::Heat);
    let mut shapes = scene_shapes(heat, hidden);
    shapes.extend(arm_shapes(env, s));
    Frame { shapes, ground_z: TABLE_TOP_Z as f32, ..Frame::default() }
}

/// A feature shown as a point cloud: each end-effector position coloured by its value (0..1) in
/// one context; the scene is drawn in that context's heat (the arm is left out: the points are
/// where its hand could be).
pub fn feature_frame(
    env: Environment,
    states: &[attune_sim::State],
    values: &[f32],
    context: (ContextElement, f32),
    title: &str,
    hidden: &[SceneObject],
) -> Frame {
    let heat = if context.0 == ContextElement::Heat {
        context.1
    } else {
        states.first().map(|s| context_value(env, s.context, ContextElement::Heat)).unwrap_or(0.0)
    };
    let positions = states.iter().map(|s| s.ee_position).collect();
    Frame {
        shapes: scene_shapes(heat, hidden),
        points: Some(PointCloud { positions, values: values.to_vec(), radius: 0.012 }),
        legend: Some(Legend {
            title: format!("{title}, {} {:.2}", context.0.name(), context.1),
            min_label: "0 low".into(),
            max_label: "1 high".into(),
        }),
        ground_z: TABLE_TOP_Z as f32,
        ..Frame::default()
    }
}
