// Exact Fresnel reflectance of a smooth dielectric for unpolarised light (pbrt-v4 9.5).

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
