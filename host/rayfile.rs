//! Ray and hit files for `raywave query`: CSV or a little-endian binary format.
//!
//! Rays, CSV: one ray a line, `ox,oy,oz,dx,dy,dz[,tmin,tmax]` (tmin 0 and tmax inf when
//! absent; `inf` is accepted); blank lines and lines starting with `#` are skipped, and a
//! first line of names, none of them a number, is a header (`nan,0,5,0,0,-1` is a ray, with
//! a NaN: an error). Rays, binary: the 8 bytes `RWRAYS01`,
//! then per ray 8 little-endian f32: origin xyz, direction xyz, tmin, tmax.
//!
//! Hits, CSV: a header line, then one line a ray: `t,object,prim,px,py,pz,nx,ny,nz,ex,ey,ez`
//! (e: the point's error bound), or `miss` alone. Hits, binary: the 8 bytes `RWHITS02`, then
//! per ray 48 bytes: f32 t (NaN on a miss), u32 object id (0xffffffff on a miss), u32
//! primitive, f32 point xyz, f32 normal xyz, f32 error bound xyz.
//!
//! Spawn targets (`raywave query --spawn`), CSV: one a line, `dx,dy,dz` (a direction) or
//! `x,y,z,w`, homogeneous (w = 0: a direction; w = 1: a point to stop short of).

use crate::error::{Error, Result};
use crate::layout::{Hit, Ray};
use std::path::Path;

pub const RAYS_MAGIC: &[u8; 8] = b"RWRAYS01";
pub const HITS_MAGIC: &[u8; 8] = b"RWHITS02";

/// CSV when the extension is `.csv`, else binary.
fn is_csv(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

fn located(path: &Path, line: usize, col: usize, msg: impl Into<String>) -> Error {
    Error::Scene { path: path.into(), line, col, msg: msg.into() }
}

pub fn read_rays(path: &Path) -> Result<Vec<Ray>> {
    let bytes = crate::files::read_input(path, "ray file")?;
    if is_csv(path) {
        let text = String::from_utf8(bytes).map_err(|e| located(path, 1, 1, format!("not UTF-8 text: {e}")))?;
        parse_rays_csv(&text, path)
    } else {
        parse_rays_binary(&bytes, path)
    }
}

/// The rows of numbers of a CSV file, each with its 1-based line: blank lines and `#`
/// comments skipped, a first line none of whose fields is a number (`inf` and `nan` are
/// numbers) taken as a header. NaN is an error, with its line and column.
fn csv_rows(text: &str, path: &Path) -> Result<Vec<(usize, Vec<f32>)>> {
    let mut rows = Vec::new();
    let mut header_seen = false;
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        if rows.is_empty() && !header_seen && trimmed.split(',').all(|f| f.trim().parse::<f32>().is_err()) {
            header_seen = true;
            continue; // header: names only
        }
        let mut values = Vec::with_capacity(8);
        let mut col = 1;
        for field in line.split(',') {
            let f = field.trim();
            let lead = field.len() - field.trim_start().len();
            let v: f32 = f.parse().map_err(|_| located(path, i + 1, col + lead, format!("'{f}' is not a number")))?;
            if v.is_nan() {
                return Err(located(path, i + 1, col + lead, format!("'{f}' is NaN: give a number (inf is allowed)")));
            }
            values.push(v);
            col += field.chars().count() + 1;
        }
        rows.push((i + 1, values));
    }
    Ok(rows)
}

pub fn parse_rays_csv(text: &str, path: &Path) -> Result<Vec<Ray>> {
    let mut rays = Vec::new();
    for (line, values) in csv_rows(text, path)? {
        let i = line - 1;
        let ray = match values[..] {
            [ox, oy, oz, dx, dy, dz] => Ray { origin: [ox, oy, oz], tmin: 0.0, dir: [dx, dy, dz], tmax: f32::INFINITY },
            [ox, oy, oz, dx, dy, dz, tmin, tmax] => Ray { origin: [ox, oy, oz], tmin, dir: [dx, dy, dz], tmax },
            _ => {
                return Err(located(path, i + 1, 1, format!("expected 6 or 8 numbers, found {}", values.len())));
            }
        };
        rays.push(ray);
    }
    Ok(rays)
}

pub fn parse_rays_binary(bytes: &[u8], path: &Path) -> Result<Vec<Ray>> {
    let Some(body) = bytes.strip_prefix(RAYS_MAGIC.as_slice()) else {
        return Err(located(path, 1, 1, "not a ray file: expected the magic RWRAYS01 (or use a .csv file)"));
    };
    if body.len() % 32 != 0 {
        return Err(located(path, 1, 1, format!("{} bytes of rays is not a multiple of 32", body.len())));
    }
    let rays: Vec<Ray> = body
        .chunks_exact(32)
        .map(|c| {
            let f: Vec<f32> = c.chunks_exact(4).map(|w| f32::from_le_bytes([w[0], w[1], w[2], w[3]])).collect();
            Ray { origin: [f[0], f[1], f[2]], dir: [f[3], f[4], f[5]], tmin: f[6], tmax: f[7] }
        })
        .collect();
    if let Some(i) = rays.iter().position(|r| bytemuck::cast_ref::<Ray, [f32; 8]>(r).iter().any(|v| v.is_nan())) {
        return Err(located(path, 1, 1, format!("ray {i} has a NaN component")));
    }
    Ok(rays)
}

/// Spawn targets for `Tracer::spawn`, CSV only (see the module's doc).
pub fn read_spawn_targets(path: &Path) -> Result<Vec<crate::SpawnTo>> {
    let bytes = crate::files::read_input(path, "spawn target file")?;
    let text = String::from_utf8(bytes).map_err(|e| located(path, 1, 1, format!("not UTF-8 text: {e}")))?;
    parse_spawn_targets(&text, path)
}

pub fn parse_spawn_targets(text: &str, path: &Path) -> Result<Vec<crate::SpawnTo>> {
    use crate::SpawnTo;
    csv_rows(text, path)?
        .into_iter()
        .map(|(line, values)| match values[..] {
            [x, y, z] | [x, y, z, 0.0] => Ok(SpawnTo::Direction([x, y, z])),
            [x, y, z, 1.0] => Ok(SpawnTo::Point([x, y, z])),
            [_, _, _, _] => Err(located(path, line, 1, "w must be 0 (a direction) or 1 (a point)")),
            _ => Err(located(path, line, 1, format!("expected 3 or 4 numbers, found {}", values.len()))),
        })
        .collect()
}

/// Encode rays in the format `path`'s extension names (what `read_rays` reads).
pub fn encode_rays(rays: &[Ray], path: &Path) -> Vec<u8> {
    if !is_csv(path) {
        return write_rays_binary(rays);
    }
    let mut s = String::from("ox,oy,oz,dx,dy,dz,tmin,tmax\n");
    for r in rays {
        let [ox, oy, oz] = r.origin;
        let [dx, dy, dz] = r.dir;
        s.push_str(&format!("{ox:e},{oy:e},{oz:e},{dx:e},{dy:e},{dz:e},{:e},{:e}\n", r.tmin, r.tmax));
    }
    s.into_bytes()
}

pub fn write_rays_binary(rays: &[Ray]) -> Vec<u8> {
    let mut out = RAYS_MAGIC.to_vec();
    for r in rays {
        for v in [r.origin[0], r.origin[1], r.origin[2], r.dir[0], r.dir[1], r.dir[2], r.tmin, r.tmax] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Encode hits in the format `path`'s extension names.
pub fn encode_hits(hits: &[Hit], path: &Path) -> Vec<u8> {
    if is_csv(path) {
        let mut s = String::from("t,object,prim,px,py,pz,nx,ny,nz,ex,ey,ez\n");
        for h in hits {
            if h.is_hit() {
                let [px, py, pz] = h.point;
                let [nx, ny, nz] = h.normal;
                let [ex, ey, ez] = h.error;
                s.push_str(&format!("{},{},{},{px},{py},{pz},{nx},{ny},{nz},{ex},{ey},{ez}\n", h.t, h.object, h.prim));
            } else {
                s.push_str("miss\n");
            }
        }
        s.into_bytes()
    } else {
        let mut out = HITS_MAGIC.to_vec();
        for h in hits {
            let t = if h.is_hit() { h.t } else { f32::NAN };
            out.extend_from_slice(&t.to_le_bytes());
            out.extend_from_slice(&h.object.to_le_bytes());
            out.extend_from_slice(&h.prim.to_le_bytes());
            for v in h.point.iter().chain(&h.normal).chain(&h.error) {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_rays_with_header_defaults_and_errors() {
        let p = Path::new("rays.csv");
        let rays =
            parse_rays_csv("ox,oy,oz,dx,dy,dz,tmin,tmax\n0,0,0, 0,0,1\n# c\n\n1,2,3,4,5,6,0.5,inf\n", p).unwrap();
        assert_eq!(rays.len(), 2);
        assert_eq!(rays[0].tmax, f32::INFINITY);
        assert_eq!(rays[1], Ray { origin: [1.0, 2.0, 3.0], tmin: 0.5, dir: [4.0, 5.0, 6.0], tmax: f32::INFINITY });
        let e = parse_rays_csv("0,0,0,1,x,0\n", p).unwrap_err().to_string();
        assert_eq!(e, "rays.csv:1:9: 'x' is not a number");
        let e = parse_rays_csv("0,0,0\n", p).unwrap_err().to_string();
        assert_eq!(e, "rays.csv:1:1: expected 6 or 8 numbers, found 3");
        assert!(parse_rays_csv("0,0,0,nan,0,0\n", p).is_err());
        // A first line with a NaN is a ray, not a header; a header is names only, once.
        let e = parse_rays_csv("nan,0,5,0,0,-1\n", p).unwrap_err().to_string();
        assert_eq!(e, "rays.csv:1:1: 'nan' is NaN: give a number (inf is allowed)");
        let e = parse_rays_csv("inf,0,5,0,0,-1\n0,0,0,0,0,1\n", p).map(|r| r.len());
        assert_eq!(e.unwrap(), 2, "inf is a number");
        let e = parse_rays_csv("ox,0,0,0,0,1\n", p).unwrap_err().to_string();
        assert_eq!(e, "rays.csv:1:1: 'ox' is not a number");
        let e = parse_rays_csv("a,b\nc,d\n", p).unwrap_err().to_string();
        assert_eq!(e, "rays.csv:2:1: 'c' is not a number");
    }

    #[test]
    fn binary_rays_round_trip_and_reject_garbage() {
        let rays = vec![Ray { origin: [1.0, 2.0, 3.0], tmin: 0.0, dir: [0.0, 0.0, -1.0], tmax: f32::INFINITY }; 3];
        let bytes = write_rays_binary(&rays);
        assert_eq!(parse_rays_binary(&bytes, Path::new("r.bin")).unwrap(), rays);
        assert!(parse_rays_binary(&bytes[..bytes.len() - 1], Path::new("r.bin")).is_err());
        assert!(parse_rays_binary(b"garbage", Path::new("r.bin")).is_err());
    }

    #[test]
    fn hits_encode_misses_distinctly() {
        let miss = Hit { object: crate::layout::NO_HIT, ..Default::default() };
        let hit = Hit {
            t: 2.0,
            object: 1,
            prim: 5,
            point: [1.0, 0.0, 0.0],
            normal: [0.0, 1.0, 0.0],
            error: [0.5, 0.25, 0.0],
            ..Default::default()
        };
        let csv = String::from_utf8(encode_hits(&[hit, miss], Path::new("h.csv"))).unwrap();
        assert_eq!(csv, "t,object,prim,px,py,pz,nx,ny,nz,ex,ey,ez\n2,1,5,1,0,0,0,1,0,0.5,0.25,0\nmiss\n");
        let bin = encode_hits(&[hit, miss], Path::new("h.bin"));
        assert_eq!(bin.len(), 8 + 2 * 48);
        assert_eq!(f32::from_le_bytes(bin[8 + 36..8 + 40].try_into().unwrap()), 0.5);
        assert!(f32::from_le_bytes(bin[56..60].try_into().unwrap()).is_nan());
    }

    #[test]
    fn spawn_targets_and_ray_files_round_trip() {
        use crate::SpawnTo;
        let p = Path::new("to.csv");
        let to = parse_spawn_targets("dx,dy,dz\n0,1,0\n1,2,3,1\n4,5,6,0\n", p).unwrap();
        assert_eq!(
            to,
            [SpawnTo::Direction([0.0, 1.0, 0.0]), SpawnTo::Point([1.0, 2.0, 3.0]), SpawnTo::Direction([4.0, 5.0, 6.0])]
        );
        assert_eq!(
            parse_spawn_targets("1,2,3,2\n", p).unwrap_err().to_string(),
            "to.csv:1:1: w must be 0 (a direction) or 1 (a point)"
        );
        assert_eq!(
            parse_spawn_targets("1,2\n", p).unwrap_err().to_string(),
            "to.csv:1:1: expected 3 or 4 numbers, found 2"
        );
        let rays = vec![Ray { origin: [1.0, 1e-30, 3.0], tmin: 0.0, dir: [0.1, 0.0, -1.0], tmax: f32::INFINITY }];
        let csv = String::from_utf8(encode_rays(&rays, Path::new("r.csv"))).unwrap();
        assert_eq!(parse_rays_csv(&csv, Path::new("r.csv")).unwrap(), rays);
        assert_eq!(parse_rays_binary(&encode_rays(&rays, Path::new("r.bin")), Path::new("r.bin")).unwrap(), rays);
    }
}
