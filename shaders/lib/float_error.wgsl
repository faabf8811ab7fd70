// Floating-point error bounds (Pharr, Jakob and Humphreys, pbrt 4th ed. section 6.8; 3rd
// ed. 3.9). Each rounded operation has a relative error of at most eps = 2^-24, and n of
// them in a row at most gamma(n) = n eps / (1 - n eps). Every intersection returns its hit
// point with a per-component bound on that point's error (the surface passes through the
// box point +- err); spawned rays start outside the box (lib/spawn_error_bounds.wgsl).

// A point and a conservative bound on the error of each of its components.
struct PointError {
    p: vec3<f32>,
    err: vec3<f32>,
}

fn gamma(n: f32) -> f32 {
    let e = n * 5.9604645e-8;
    return e / (1.0 - e);
}

// gamma(n) in the ray-primitive tests' arithmetic (`real`: f32, or f64 in the f64
// precision mode), of that type's own unit roundoff.
fn real_gamma(n: real) -> real {
    let e = n * REAL_EPSILON;
    return e / (1.0 - e);
}

fn f32_infinity() -> f32 {
    return bitcast<f32>(0x7f800000u);
}

// The next float above each component (pbrt's NextFloatUp, by the bits: both zeros step
// to the smallest positive denormal). Components are finite.
fn next_float_up(v: vec3<f32>) -> vec3<f32> {
    let b = bitcast<vec3<u32>>(select(v, vec3<f32>(0.0), v == vec3<f32>(0.0)));
    return bitcast<vec3<f32>>(select(b - 1u, b + 1u, v >= vec3<f32>(0.0)));
}

// The next float below each component (both zeros step to the smallest negative denormal).
fn next_float_down(v: vec3<f32>) -> vec3<f32> {
    let b = bitcast<vec3<u32>>(select(v, vec3<f32>(bitcast<f32>(0x80000000u)), v == vec3<f32>(0.0)));
    return bitcast<vec3<f32>>(select(b - 1u, b + 1u, v <= vec3<f32>(0.0)));
}
