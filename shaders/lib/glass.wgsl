// Smooth dielectrics: exact Fresnel reflectance (lib/fresnel.wgsl) and Snell refraction
// (pbrt-v4 9.5), the other side of each interface being vacuum (IOR 1).

// Both children of a glass hit: reflected (weight F) and, unless totally reflected,
// refracted (weight 1 - F). d: unit direction; n: unit normal on the incoming side.
fn spawn_glass(d: vec3<f32>, n: vec3<f32>, front: bool, ior: f32, weight: vec3<f32>) {
    let cos_i = min(-dot(n, d), 1.0);
    let eta = select(1.0 / ior, ior, front);
    let f = fresnel_dielectric(cos_i, eta);
    spawn_child(reflect(d, n), weight * f);
    if f < 1.0 {
        let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
        let cos_t = sqrt(1.0 - sin2_t);
        let t = d / eta + (cos_i / eta - cos_t) * n;
        spawn_child(normalize(t), weight * (1.0 - f));
    }
}
