// The viewer's scene shaders: background, ground (grid + soft contact shadows), ground strokes
// and lit capsules. Colours are linear; `encode` converts to sRGB when the target is not sRGB.

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    // Direction towards the key light (xyz).
    light: vec4<f32>,
    // Viewport origin and size in pixels.
    viewport: vec4<f32>,
    // Ground centre x, height, centre z, radius.
    ground: vec4<f32>,
    // x: 1 = encode sRGB in the shader, y: grid spacing (m), z: shadow strength, w: unused.
    params: vec4<f32>,
    bg_top: vec4<f32>,
    bg_bottom: vec4<f32>,
    ground_color: vec4<f32>,
    grid_color: vec4<f32>,
    // Floor area covered by the shadow mask: min x, min z, size x, size z.
    shadow_rect: vec4<f32>,
};

@group(0) @binding(0) var<uniform> g: Globals;
// Soft contact shadows, rendered into a floor-space mask before the scene (see vs_shadow).
@group(0) @binding(1) var shadow_mask: texture_2d<f32>;
@group(0) @binding(2) var shadow_sampler: sampler;

fn encode(c: vec3<f32>) -> vec3<f32> {
    if (g.params.x < 0.5) {
        return c;
    }
    let lo = c * 12.92;
    let hi = 1.055 * pow(max(c, vec3<f32>(0.0)), vec3<f32>(1.0 / 2.4)) - 0.055;
    return select(hi, lo, c <= vec3<f32>(0.0031308));
}

// Background at a fragment position (pixels): a soft vertical gradient.
fn background(frag: vec2<f32>) -> vec3<f32> {
    let v = clamp((frag.y - g.viewport.y) / max(g.viewport.w, 1.0), 0.0, 1.0);
    return mix(g.bg_top.rgb, g.bg_bottom.rgb, v);
}

// ---------------------------------------------------------------- background
struct BgOut {
    @builtin(position) pos: vec4<f32>,
};

@vertex
fn vs_background(@builtin(vertex_index) i: u32) -> BgOut {
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    var o: BgOut;
    o.pos = vec4<f32>(uv * 2.0 - 1.0, 1.0, 1.0);
    return o;
}

@fragment
fn fs_background(in: BgOut) -> @location(0) vec4<f32> {
    return vec4<f32>(encode(background(in.pos.xy)), 1.0);
}

// ---------------------------------------------------------------- ground
struct GroundOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) world: vec3<f32>,
};

fn ground_corner(i: u32) -> vec2<f32> {
    var c = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(-1.0, 1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(1.0, -1.0),
    );
    return c[i];
}

@vertex
fn vs_ground(@builtin(vertex_index) i: u32) -> GroundOut {
    let xz = g.ground.xz + ground_corner(i) * g.ground.w;
    let world = vec3<f32>(xz.x, g.ground.y, xz.y);
    var o: GroundOut;
    o.pos = g.view_proj * vec4<f32>(world, 1.0);
    o.world = world;
    return o;
}

// Floor colour with grid lines, fading into the background towards the rim.
fn floor_color(world: vec3<f32>, frag: vec2<f32>) -> vec3<f32> {
    let q = world.xz / g.params.y;
    let w = max(fwidth(q), vec2<f32>(1e-4));
    let d = abs(fract(q - 0.5) - 0.5) / w;
    let line = 1.0 - min(min(d.x, d.y), 1.0);
    // Lines thin out with distance so the far floor does not turn into a grey wash.
    let fade_lines = 1.0 - smoothstep(0.35, 1.0, max(w.x, w.y));
    var c = mix(g.ground_color.rgb, g.grid_color.rgb, line * fade_lines);
    let r = length(world.xz - g.ground.xz) / g.ground.w;
    return mix(c, background(frag), smoothstep(0.45, 0.95, r));
}

fn shadow_at(world: vec3<f32>) -> f32 {
    if (g.params.z <= 0.0) {
        return 0.0;
    }
    let uv = (world.xz - g.shadow_rect.xy) / g.shadow_rect.zw;
    if (any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0))) {
        return 0.0;
    }
    return textureSampleLevel(shadow_mask, shadow_sampler, uv, 0.0).r;
}

@fragment
fn fs_ground(in: GroundOut) -> @location(0) vec4<f32> {
    let c = floor_color(in.world, in.pos.xy) * (1.0 - shadow_at(in.world) * g.params.z);
    return vec4<f32>(encode(c), 1.0);
}

// ---------------------------------------------------------------- capsules
struct Capsule {
    @location(1) a: vec3<f32>,
    @location(2) radius: f32,
    @location(3) b: vec3<f32>,
    @location(4) shadow: f32,
    @location(5) color: vec4<f32>,
};

struct BodyOut {
    @builtin(position) @invariant pos: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

@vertex
fn vs_capsule(@location(0) local: vec4<f32>, inst: Capsule) -> BodyOut {
    let d = inst.b - inst.a;
    let len = length(d);
    var axis = vec3<f32>(0.0, 1.0, 0.0);
    if (len > 1e-6) {
        axis = d / len;
    }
    var helper = vec3<f32>(0.0, 1.0, 0.0);
    if (abs(axis.y) > 0.99) {
        helper = vec3<f32>(1.0, 0.0, 0.0);
    }
    let t1 = normalize(cross(helper, axis));
    let t2 = cross(t1, axis);
    let n = t1 * local.x + axis * local.y + t2 * local.z;
    let world = mix(inst.a, inst.b, local.w) + n * inst.radius;
    var o: BodyOut;
    o.pos = g.view_proj * vec4<f32>(world, 1.0);
    o.world = world;
    o.normal = n;
    o.color = inst.color;
    return o;
}

@fragment
fn fs_capsule(in: BodyOut) -> @location(0) vec4<f32> {
    let n = normalize(in.normal);
    let v = normalize(g.eye.xyz - in.world);
    let l = normalize(g.light.xyz);
    let base = in.color.rgb;
    let key = max(dot(n, l), 0.0);
    // Sky above, warm bounce from the floor below.
    let hemi = mix(vec3<f32>(0.30, 0.29, 0.28), vec3<f32>(0.62, 0.66, 0.72), n.y * 0.5 + 0.5);
    let fill = max(dot(n, normalize(vec3<f32>(-l.x, 0.3, -l.z))), 0.0) * 0.18;
    // Darker near the floor (contact), full light from 30 cm up.
    let ao = mix(0.62, 1.0, smoothstep(0.0, 0.3, in.world.y - g.ground.y));
    let h = normalize(l + v);
    let spec = pow(max(dot(n, h), 0.0), 40.0) * 0.18 * key;
    let rim = pow(1.0 - max(dot(n, v), 0.0), 3.0) * 0.12;
    let c = base * (hemi * ao + key * 0.75 + fill) + vec3<f32>(spec + rim * ao);
    return vec4<f32>(encode(c), in.color.a);
}

// ---------------------------------------------------------------- shadows
// Each capsule's shadow is a soft 2D capsule where it lands on the floor along the light,
// fainter and wider the higher the capsule is. They are drawn into a floor-space mask with
// `max` blending, so overlapping shadows do not darken twice, and the floor samples the mask.
struct ShadowOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) xz: vec2<f32>,
    @location(1) seg: vec4<f32>,
    // radius, height above floor at a, at b, strength
    @location(2) info: vec4<f32>,
};

// Where `p` lands on the floor along the light.
fn project(p: vec3<f32>) -> vec2<f32> {
    let l = normalize(g.light.xyz);
    let t = (p.y - g.ground.y) / max(l.y, 0.2);
    return p.xz - l.xz * t;
}

// Shadows fade out completely for capsules this high (metres above the floor).
const SHADOW_FADE: f32 = 1.4;

@vertex
fn vs_shadow(@builtin(vertex_index) i: u32, inst: Capsule) -> ShadowOut {
    let pa = project(inst.a);
    let pb = project(inst.b);
    let ha = max(inst.a.y - g.ground.y - inst.radius, 0.0);
    let hb = max(inst.b.y - g.ground.y - inst.radius, 0.0);
    let reach = inst.radius * 1.6 + min(max(ha, hb), SHADOW_FADE) * 0.35 + 0.02;
    let lo = min(pa, pb) - vec2<f32>(reach);
    let hi = max(pa, pb) + vec2<f32>(reach);
    let c = ground_corner(i) * 0.5 + 0.5;
    let xz = mix(lo, hi, c);
    let uv = (xz - g.shadow_rect.xy) / g.shadow_rect.zw;
    var o: ShadowOut;
    o.pos = vec4<f32>(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0, 0.5, 1.0);
    if (inst.shadow <= 0.0 || min(ha, hb) >= SHADOW_FADE) {
        // No shadow: a degenerate triangle outside the clip volume.
        o.pos = vec4<f32>(2.0, 2.0, 2.0, 1.0);
    }
    o.xz = xz;
    o.seg = vec4<f32>(pa, pb);
    o.info = vec4<f32>(inst.radius, ha, hb, inst.shadow);
    return o;
}

@fragment
fn fs_shadow(in: ShadowOut) -> @location(0) vec4<f32> {
    let p = in.xz;
    let a = in.seg.xy;
    let ab = in.seg.zw - a;
    let t = clamp(dot(p - a, ab) / max(dot(ab, ab), 1e-8), 0.0, 1.0);
    let d = length(p - (a + ab * t));
    let h = mix(in.info.y, in.info.z, t);
    let r = in.info.x;
    let soft = r * 0.5 + h * 0.3;
    let cover = 1.0 - smoothstep(r - soft * 0.5, r + soft, d);
    let fade = 1.0 - smoothstep(0.0, SHADOW_FADE, h);
    return vec4<f32>(cover * in.info.w * fade, 0.0, 0.0, 1.0);
}

// ---------------------------------------------------------------- strokes
struct Stroke {
    @location(1) ab: vec4<f32>,
    // half width, inner radius, lift, unused
    @location(2) shape: vec4<f32>,
    @location(3) color: vec4<f32>,
};

struct StrokeOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) xz: vec2<f32>,
    @location(1) ab: vec4<f32>,
    @location(2) shape: vec4<f32>,
    @location(3) color: vec4<f32>,
};

@vertex
fn vs_stroke(@builtin(vertex_index) i: u32, inst: Stroke) -> StrokeOut {
    let reach = inst.shape.x + 0.01;
    let lo = min(inst.ab.xy, inst.ab.zw) - vec2<f32>(reach);
    let hi = max(inst.ab.xy, inst.ab.zw) + vec2<f32>(reach);
    let c = ground_corner(i) * 0.5 + 0.5;
    let xz = mix(lo, hi, c);
    var o: StrokeOut;
    o.pos = g.view_proj * vec4<f32>(xz.x, g.ground.y + inst.shape.z, xz.y, 1.0);
    o.xz = xz;
    o.ab = inst.ab;
    o.shape = inst.shape;
    o.color = inst.color;
    return o;
}

@fragment
fn fs_stroke(in: StrokeOut) -> @location(0) vec4<f32> {
    let a = in.ab.xy;
    let ab = in.ab.zw - a;
    let t = clamp(dot(in.xz - a, ab) / max(dot(ab, ab), 1e-10), 0.0, 1.0);
    let d = length(in.xz - (a + ab * t));
    let aa = max(fwidth(d), 1e-5);
    var cover = 1.0 - smoothstep(in.shape.x - aa, in.shape.x + aa, d);
    if (in.shape.y > 0.0) {
        cover = cover * smoothstep(in.shape.y - aa, in.shape.y + aa, d);
    }
    if (cover <= 0.002) {
        discard;
    }
    let shade = 1.0 - 0.8 * g.params.z * shadow_at(vec3<f32>(in.xz.x, g.ground.y, in.xz.y));
    return vec4<f32>(encode(in.color.rgb * shade), in.color.a * cover);
}
