// The classic Phong specular term ks (R.V)^n per unit irradiance (not energy conserving,
// and, as in the classic model, not multiplied by N.L). R mirrors the light direction wi
// about n; V = -d points to the viewer.
fn phong_specular(m: Material, n: vec3<f32>, d: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    let r = reflect(-wi, n);
    return m.specular * pow(max(dot(r, -d), 0.0), m.exponent);
}
