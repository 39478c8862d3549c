//! The web console's static assets, embedded at compile time so the server needs no web root.
//!
//! The console is plain HTML, CSS and ES modules under `web-console/assets/` (three.js vendored under
//! `assets/vendor/three`, with its licence); `build.rs` turns every file there into an
//! `include_bytes!` entry. There is no build step for the JavaScript and nothing is fetched from the
//! internet at run time. The server maps `GET /<path>` to [`asset`].

include!(concat!(env!("OUT_DIR"), "/assets.rs"));

/// One embedded file and the `Content-Type` to serve it with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Asset {
    pub body: &'static [u8],
    pub content_type: &'static str,
    /// A strong validator of the body (quoted, as in an `ETag` header): the start of its SHA-256.
    pub etag: &'static str,
}

/// The embedded file at `path` (relative to the console's root, with or without a leading `/`).
/// `""`, `"/"` and `"index.html"` are the console page. Unknown paths, and paths that try to climb
/// out of the asset tree, are `None`.
pub fn asset(path: &str) -> Option<Asset> {
    let path = path.trim_start_matches('/');
    let path = if path.is_empty() { "index.html" } else { path };
    if path.split('/').any(|part| part == ".." || part == ".") {
        return None;
    }
    FILES
        .iter()
        .find(|(name, _, _)| *name == path)
        .map(|(name, body, etag)| Asset {
            body,
            content_type: content_type(name),
            etag,
        })
}

/// Paths of every embedded file (for the server's route listing and for tests).
pub fn paths() -> impl Iterator<Item = &'static str> {
    FILES.iter().map(|(name, _, _)| *name)
}

/// The `Content-Type` for a file name, by its extension. Module scripts must be served as JavaScript
/// or browsers refuse to run them.
pub fn content_type(name: &str) -> &'static str {
    let ext = name.rsplit_once('.').map(|(_, ext)| ext).unwrap_or("");
    match ext {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "json" => "application/json",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        "ico" => "image/x-icon",
        _ => "text/plain; charset=utf-8",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn root_and_index_are_the_page() {
        let root = asset("").expect("root");
        assert_eq!(root, asset("index.html").expect("index"));
        assert_eq!(root, asset("/").expect("slash"));
        assert_eq!(root.content_type, "text/html; charset=utf-8");
        assert!(std::str::from_utf8(root.body)
            .expect("utf-8")
            .contains("<html"));
    }

    #[test]
    fn scripts_are_javascript_and_unknown_paths_are_none() {
        let main = asset("js/main.js").expect("main module");
        assert!(main.content_type.starts_with("text/javascript"));
        assert!(asset("vendor/three/three.module.js").is_some());
        assert!(
            asset("vendor/three/LICENSE").is_some(),
            "vendored libraries ship their licence"
        );
        assert_eq!(asset("nope.js"), None);
        assert_eq!(asset("../Cargo.toml"), None);
        assert_eq!(asset("js/../index.html"), None);
    }

    #[test]
    fn every_file_has_a_distinct_quoted_etag() {
        let mut seen = std::collections::HashMap::new();
        for name in paths() {
            let a = asset(name).expect("listed");
            assert!(
                a.etag.len() == 34 && a.etag.starts_with('"') && a.etag.ends_with('"'),
                "{name}: {}",
                a.etag
            );
            if let Some(other) = seen.insert(a.etag, (name, a.body)) {
                assert_eq!(other.1, a.body, "{name} and {} share an ETag", other.0);
            }
        }
    }

    /// Every module the page imports (relative imports and the import map) is embedded, so the page
    /// cannot load half-way because a file was forgotten.
    #[test]
    fn every_import_resolves_to_an_embedded_file() {
        let mut missing = Vec::new();
        for name in paths().filter(|n| n.starts_with("js/") && n.ends_with(".js")) {
            let text = std::str::from_utf8(asset(name).expect("listed").body).expect("utf-8");
            let dir = name.rsplit_once('/').map(|(d, _)| d).unwrap_or("");
            for spec in imports(text) {
                if spec == "three" || spec.starts_with("three/") {
                    continue; // resolved through the import map, checked below
                }
                let resolved = resolve(dir, &spec);
                if asset(&resolved).is_none() {
                    missing.push(format!("{name} imports {spec} ({resolved})"));
                }
            }
        }
        let page = std::str::from_utf8(asset("").expect("page").body).expect("utf-8");
        for target in [
            "./vendor/three/three.module.js",
            "./vendor/three/OrbitControls.js",
            "./js/main.js",
        ] {
            assert!(page.contains(target), "index.html references {target}");
            assert!(
                asset(target.trim_start_matches("./")).is_some(),
                "{target} is embedded"
            );
        }
        assert!(missing.is_empty(), "unresolved imports: {missing:?}");
    }

    /// Nothing is fetched from the internet at run time: no script, style or import points off the
    /// server.
    #[test]
    fn no_asset_loads_anything_from_another_host() {
        for name in
            paths().filter(|n| n.ends_with(".html") || n.ends_with(".css") || n.starts_with("js/"))
        {
            let text = std::str::from_utf8(asset(name).expect("listed").body).expect("utf-8");
            for needle in [
                "src=\"http",
                "href=\"http",
                "from \"http",
                "from 'http",
                "url(http",
                "import(\"http",
            ] {
                assert!(
                    !text.contains(needle),
                    "{name} loads from another host ({needle})"
                );
            }
        }
    }

    fn imports(text: &str) -> Vec<String> {
        let mut out = Vec::new();
        for line in text.lines() {
            let line = line.trim();
            if !(line.starts_with("import ")
                || line.starts_with("} from ")
                || line.starts_with("export "))
            {
                continue;
            }
            if let Some(idx) = line.find(" from ") {
                let rest = &line[idx + 6..];
                if let Some(q) = rest.chars().next().filter(|c| *c == '"' || *c == '\'') {
                    if let Some(end) = rest[1..].find(q) {
                        out.push(rest[1..1 + end].to_string());
                    }
                }
            }
        }
        out
    }

    fn resolve(dir: &str, spec: &str) -> String {
        let mut parts: Vec<&str> = if dir.is_empty() {
            Vec::new()
        } else {
            dir.split('/').collect()
        };
        for part in spec.split('/') {
            match part {
                "." => {}
                ".." => {
                    parts.pop();
                }
                p => parts.push(p),
            }
        }
        parts.join("/")
    }
}
