//! The operator dashboard's files at `/`: `index.html` (also at `/index.html`) and the
//! `js/`, `css/` and `assets/` folders of `web/`. Built into the binary at compile time,
//! so a binary started from any directory serves its dashboard; `--web DIR` serves them
//! from disk instead (development: edit, reload). Nothing else of `web/` (its tests,
//! `package.json`, `node_modules`) is built in or served.
//!
//! The built-in files carry an `ETag` (a hash of their bytes) and `Cache-Control:
//! no-cache`: the names are not hashed, so a browser must revalidate every file (a
//! `304 Not Modified` when unchanged) to pick up a new binary's dashboard.

use std::path::Path;

use axum::Router;
use axum::http::header::{CACHE_CONTROL, CONTENT_TYPE, ETAG, IF_NONE_MATCH};
use axum::http::{HeaderMap, HeaderValue, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use rust_embed::RustEmbed;
use tower_http::services::{ServeDir, ServeFile};

use super::error::ApiError;

/// `web/`'s served files, built in.
#[derive(RustEmbed)]
#[folder = "web/"]
#[include = "index.html"]
#[include = "js/**"]
#[include = "css/**"]
#[include = "assets/**"]
struct Builtin;

/// The folders of `web/` served besides `index.html`.
const FOLDERS: [&str; 3] = ["js", "css", "assets"];

/// Adds the dashboard's routes: from `dir` when given, else the built-in copy.
pub fn routes(router: Router, dir: Option<&Path>) -> Router {
    match dir {
        Some(dir) => from_dir(router, dir),
        None => FOLDERS.iter().fold(
            router
                .route("/", get(builtin))
                .route("/index.html", get(builtin)),
            |r, folder| r.route(&format!("/{folder}/{{*path}}"), get(builtin)),
        ),
    }
}

/// The files as they are on disk under `dir` (`--web DIR`).
fn from_dir(router: Router, dir: &Path) -> Router {
    let index = dir.join("index.html");
    let router = router
        .route_service("/", ServeFile::new(&index))
        .route_service("/index.html", ServeFile::new(&index));
    FOLDERS.iter().fold(router, |r, folder| {
        r.nest_service(&format!("/{folder}"), ServeDir::new(dir.join(folder)))
    })
}

/// One built-in file by its path, `304` when the client's `If-None-Match` names it.
async fn builtin(uri: Uri, headers: HeaderMap) -> Response {
    let path = match uri.path().trim_start_matches('/') {
        "" => "index.html",
        p => p,
    };
    let Some(file) = Builtin::get(path) else {
        return ApiError::NotFound("no such page".into()).into_response();
    };
    let etag = etag_of(&file.metadata.sha256_hash());
    let cache = [
        (CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        (ETAG, etag.clone()),
    ];
    if headers
        .get(IF_NONE_MATCH)
        .is_some_and(|v| if_none_match_names(v, &etag))
    {
        return (StatusCode::NOT_MODIFIED, cache).into_response();
    }
    let content_type = HeaderValue::from_str(file.metadata.mimetype())
        .unwrap_or(HeaderValue::from_static("application/octet-stream"));
    (cache, [(CONTENT_TYPE, content_type)], file.data).into_response()
}

/// A strong ETag: the first 16 bytes of the file's SHA-256, in hex and quotes.
fn etag_of(sha256: &[u8; 32]) -> HeaderValue {
    let hex: String = sha256[..16].iter().map(|b| format!("{b:02x}")).collect();
    HeaderValue::from_str(&format!("\"{hex}\"")).unwrap_or(HeaderValue::from_static("\"\""))
}

/// Whether an `If-None-Match` value (`*` or a list of tags, weak or strong) names `etag`
/// (RFC 9110 §13.1.2: the weak comparison).
fn if_none_match_names(value: &HeaderValue, etag: &HeaderValue) -> bool {
    let (Ok(value), Ok(etag)) = (value.to_str(), etag.to_str()) else {
        return false;
    };
    value
        .split(',')
        .map(str::trim)
        .any(|tag| tag == "*" || tag.strip_prefix("W/").unwrap_or(tag) == etag)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dashboard_is_built_in_and_nothing_else_of_web() {
        for path in ["index.html", "js/app.js", "js/api.js", "css/style.css"] {
            let on_disk =
                std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("web").join(path))
                    .unwrap();
            assert_eq!(Builtin::get(path).unwrap().data.as_ref(), on_disk, "{path}");
        }
        let names: Vec<String> = Builtin::iter().map(|p| p.into_owned()).collect();
        assert!(
            names
                .iter()
                .all(|n| n == "index.html"
                    || FOLDERS.iter().any(|f| n.starts_with(&format!("{f}/")))),
            "{names:?}"
        );
        assert!(Builtin::get("package.json").is_none());
        assert!(Builtin::get("README.md").is_none());
    }

    #[test]
    fn if_none_match_is_the_weak_comparison() {
        let etag = HeaderValue::from_static("\"abc\"");
        let names = |v: &'static str| if_none_match_names(&HeaderValue::from_static(v), &etag);
        assert!(names("\"abc\""));
        assert!(names("W/\"abc\""));
        assert!(names("\"x\", \"abc\""));
        assert!(names("*"));
        assert!(!names("\"abcd\""));
        assert!(!names("abc"));
    }
}
