//! A Wavefront MTL reader. tobj's own panics on colours with fewer than three components
//! (which the MTL spec allows), so fastpt parses MTL itself and hands tobj the result.

use crate::error::Error;
use std::collections::HashMap;
use std::path::Path;

/// Reads every material of an MTL file. Unknown statements are kept in `unknown_param`.
pub fn parse(path: &Path, text: &str) -> Result<Vec<tobj::Material>, Error> {
    let mut materials: Vec<tobj::Material> = Vec::new();
    for (index, raw) in text.lines().enumerate() {
        let line_no = index + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut words = line.split_whitespace();
        let Some(key) = words.next() else { continue };
        let rest: Vec<&str> = words.collect();
        let bad = |what: &str| Error::at_line(path, line_no, format!("{key}: {what}"));
        if key == "newmtl" {
            let name = line[6..].trim();
            if name.is_empty() {
                return Err(bad("material without a name"));
            }
            materials.push(tobj::Material { name: name.to_owned(), ..Default::default() });
            continue;
        }
        let Some(m) = materials.last_mut() else {
            return Err(bad("statement before the first newmtl"));
        };
        let numbers = || -> Result<Vec<f32>, Error> {
            rest.iter()
                .map(|w| w.parse::<f32>().ok().filter(|v| v.is_finite()).ok_or_else(|| bad(&format!("`{w}` is not a finite number"))))
                .collect()
        };
        let colour = || -> Result<[f32; 3], Error> {
            match numbers()?.as_slice() {
                [v] => Ok([*v; 3]),
                [r, g, b] => Ok([*r, *g, *b]),
                _ => Err(bad("expects 1 or 3 numbers")),
            }
        };
        let scalar = || -> Result<f32, Error> {
            match numbers()?.as_slice() {
                [v] => Ok(*v),
                _ => Err(bad("expects one number")),
            }
        };
        // A texture statement may carry options (`-s 1 1 1 file.png`): the file is last.
        let texture = || -> Result<String, Error> { rest.last().map(|s| s.to_string()).ok_or_else(|| bad("missing file name")) };
        match key {
            "Ka" => m.ambient = Some(colour()?),
            "Kd" => m.diffuse = Some(colour()?),
            "Ks" => m.specular = Some(colour()?),
            "Ke" => m.emissive = Some(colour()?),
            "Ns" => m.shininess = Some(scalar()?),
            "Ni" => m.optical_density = Some(scalar()?),
            "d" => m.dissolve = Some(scalar()?),
            "illum" => {
                let v = scalar()?;
                if !(0.0..=10.0).contains(&v) || v.fract() != 0.0 {
                    return Err(bad("expects an integer model 0..10"));
                }
                m.illumination_model = Some(v as u8);
            }
            "map_Ka" => m.ambient_texture = Some(texture()?),
            "map_Kd" => m.diffuse_texture = Some(texture()?),
            "map_Ks" => m.specular_texture = Some(texture()?),
            "map_Ns" => m.shininess_texture = Some(texture()?),
            "map_d" => m.dissolve_texture = Some(texture()?),
            "map_Bump" | "map_bump" | "bump" | "norm" => m.normal_texture = Some(texture()?),
            _ => {
                m.unknown_param.insert(key.to_owned(), rest.join(" "));
            }
        }
    }
    Ok(materials)
}

/// The tobj material-loader result for `materials`.
pub fn as_tobj(materials: Vec<tobj::Material>) -> tobj::MTLLoadResult {
    let names: HashMap<String, usize> = materials.iter().enumerate().map(|(i, m)| (m.name.clone(), i)).collect();
    Ok((materials, names.into_iter().collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_fields_fastpt_uses_and_keeps_the_rest() {
        let text = "# comment\nnewmtl a\nKd 0.5\nKe 1 2 3\nNs 20\nillum 2\nmap_Kd -s 1 1 1 tex.png\nPr 0.3\nnewmtl b\nKd 0.1 0.2 0.3\n";
        let m = parse(Path::new("x.mtl"), text).unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!(m[0].diffuse, Some([0.5; 3]));
        assert_eq!(m[0].emissive, Some([1.0, 2.0, 3.0]));
        assert_eq!(m[0].illumination_model, Some(2));
        assert_eq!(m[0].diffuse_texture.as_deref(), Some("tex.png"));
        assert_eq!(m[0].unknown_param.get("Pr").map(String::as_str), Some("0.3"));
        assert_eq!(m[1].diffuse, Some([0.1, 0.2, 0.3]));
    }

    #[test]
    fn errors_name_file_and_line() {
        let e = parse(Path::new("x.mtl"), "newmtl a\nKd 1 1\n").unwrap_err().to_string();
        assert!(e.starts_with("x.mtl:2: Kd"), "{e}");
        let e = parse(Path::new("x.mtl"), "Kd 1 1 1\n").unwrap_err().to_string();
        assert!(e.contains("x.mtl:1"), "{e}");
        let e = parse(Path::new("x.mtl"), "newmtl a\nKe nan 1 1\n").unwrap_err().to_string();
        assert!(e.contains("not a finite number"), "{e}");
        // An illumination model is an integer from 0 to 10: both ends are, 2.5 and 11 are not.
        for good in ["0", "10"] {
            assert!(parse(Path::new("x.mtl"), &format!("newmtl a\nillum {good}\n")).is_ok(), "illum {good}");
        }
        for bad in ["2.5", "11", "-1"] {
            let e = parse(Path::new("x.mtl"), &format!("newmtl a\nillum {bad}\n")).unwrap_err().to_string();
            assert!(e.contains("x.mtl:2: illum: expects an integer model 0..10"), "illum {bad}: {e}");
        }
    }
}
