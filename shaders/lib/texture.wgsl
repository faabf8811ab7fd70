// Image textures: bilinear filtering of linear RGBA texels (host/scene decodes sRGB),
// repeating in u and, for surfaces, in v; (u, v) = (0, 0) is the image's bottom left.

fn texel(t: TextureInfo, x: u32, y: u32) -> vec4<f32> {
    return texels_at(t.offset + y * t.width + x);
}

// repeat_v: false clamps v (environment images, whose rows end at the poles).
fn sample_texture(id: u32, uv: vec2<f32>, repeat_v: bool) -> vec3<f32> {
    let t = texture_infos[id];
    let size = vec2<f32>(f32(t.width), f32(t.height));
    let v = select(clamp(uv.y, 0.0, 1.0), fract(uv.y), repeat_v);
    // Texel centres sit at half-integers; row 0 is the top of the image.
    let p = vec2<f32>(fract(uv.x), 1.0 - v) * size - 0.5;
    let f = fract(p);
    let base = vec2<i32>(floor(p));
    let w = i32(t.width);
    let h = i32(t.height);
    let x0 = u32((base.x % w + w) % w);
    let x1 = u32(((base.x + 1) % w + w) % w);
    var y0: u32;
    var y1: u32;
    if repeat_v {
        y0 = u32((base.y % h + h) % h);
        y1 = u32(((base.y + 1) % h + h) % h);
    } else {
        y0 = u32(clamp(base.y, 0, h - 1));
        y1 = u32(clamp(base.y + 1, 0, h - 1));
    }
    let top = mix(texel(t, x0, y0), texel(t, x1, y0), f.x);
    let bottom = mix(texel(t, x0, y1), texel(t, x1, y1), f.x);
    return mix(top, bottom, f.y).xyz;
}

// The albedo times the material's image, if it has one.
fn textured(m: Material, hit: Hit, albedo: vec3<f32>) -> vec3<f32> {
    if m.texture == NO_TEXTURE {
        return albedo;
    }
    return albedo * sample_texture(m.texture, surface_uv(hit), true);
}
