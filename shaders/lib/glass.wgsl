// Smooth dielectrics: exact Fresnel reflectance of unpolarised light and Snell refraction
// (pbrt-v4 9.5), the other side of each interface being vacuum (IOR 1).

// Fresnel reflectance for cos_i = cos of the incident angle (> 0) and eta = n_t / n_i.
// Total internal reflection gives 1.
fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = sqrt(1.0 - sin2_t);
    let r_parl = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5 * (r_parl * r_parl + r_perp * r_perp);
}

// Both children of a glass hit: reflected (weight F) and, unless totally reflected,
// refracted (weight 1 - F). n: unit normal on the incoming side; d: unit direction.
fn spawn_glass(i: u32, pixel: u32, p: vec3<f32>, n: vec3<f32>, d: vec3<f32>, front: bool, ior: f32, weight: vec3<f32>) {
    let cos_i = min(-dot(n, d), 1.0);
    let eta = select(1.0 / ior, ior, front);
    let f = fresnel_dielectric(cos_i, eta);
    spawn_child(i, pixel, p, n, reflect(d, n), weight * f);
    if f < 1.0 {
        let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
        let cos_t = sqrt(1.0 - sin2_t);
        let t = d / eta + (cos_i / eta - cos_t) * n;
        spawn_child(i, pixel, p, -n, normalize(t), weight * (1.0 - f));
    }
}
