//! The reference pages against the code they describe: `docs/api.md` against the OpenAPI
//! document, the router and the error codes the server emits; `docs/config.md` against the
//! parsed built-in config (every key, and the value the built-in arm uses).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on purpose

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use axum::body::Body;
use axum::http::Request;
use pneumarm::config::ArmConfig;
use pneumarm::protocol::ErrorCode;
use pneumarm_server::api::{app, openapi::ApiDoc};
use serde_json::Value;
use tower::ServiceExt;
use utoipa::OpenApi;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(repo().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// The part of a markdown text under the `## title` heading, up to the next `## ` heading.
fn section<'a>(text: &'a str, title: &str) -> &'a str {
    let head = format!("\n## {title}\n");
    let start = text
        .find(&head)
        .unwrap_or_else(|| panic!("no `## {title}` section"))
        + head.len();
    let rest = &text[start..];
    rest.find("\n## ").map_or(rest, |end| &rest[..end])
}

/// The `code spans` of a text.
fn code_spans(text: &str) -> Vec<&str> {
    text.split('`').skip(1).step_by(2).collect()
}

/// The cells of every table row of a text (header and separator rows included).
fn table_rows(text: &str) -> Vec<Vec<&str>> {
    text.lines()
        .filter(|l| l.starts_with('|'))
        .map(|l| l.trim_matches('|').split('|').map(str::trim).collect())
        .collect()
}

/// Every string in `enum` lists of a `property` anywhere below `schema`.
fn tags(schema: &Value, property: &str, out: &mut BTreeSet<String>) {
    match schema {
        Value::Object(map) => {
            if let Some(list) = map
                .get("properties")
                .and_then(|p| p.get(property))
                .and_then(|t| t.get("enum"))
                .and_then(Value::as_array)
            {
                out.extend(list.iter().filter_map(Value::as_str).map(String::from));
            }
            for v in map.values() {
                tags(v, property, out);
            }
        }
        Value::Array(list) => list.iter().for_each(|v| tags(v, property, out)),
        _ => {}
    }
}

fn openapi() -> Value {
    serde_json::to_value(ApiDoc::openapi()).unwrap()
}

/// `(METHOD, path)` of every `### `METHOD /path`` heading of docs/api.md.
fn documented_endpoints(api_md: &str) -> BTreeSet<(String, String)> {
    api_md
        .lines()
        .filter_map(|l| l.strip_prefix("### `")?.strip_suffix('`'))
        .filter_map(|h| {
            let (m, p) = h.split_once(' ')?;
            Some((m.to_owned(), p.to_owned()))
        })
        .collect()
}

#[test]
fn api_md_documents_every_path_of_the_openapi_document() {
    let api_md = read("docs/api.md");
    let documented = documented_endpoints(&api_md);
    let doc = openapi();
    let paths = doc["paths"].as_object().expect("paths");
    assert!(!paths.is_empty());
    let mut missing = Vec::new();
    for (path, item) in paths {
        for method in ["get", "put", "post", "delete", "patch", "head", "options"] {
            if item.get(method).is_some() {
                let m = method.to_uppercase();
                if !documented.contains(&(m.clone(), path.clone())) {
                    missing.push(format!("### `{m} {path}`"));
                }
            }
        }
    }
    assert!(
        missing.is_empty(),
        "docs/api.md lacks the headings {missing:?}"
    );
}

/// Every endpoint docs/api.md documents exists: it is in the OpenAPI document, or it is a `GET`
/// the router answers (the document's own URL). Only `GET`s are sent, so the check has no side
/// effects (a documented `POST /api/recording` would start a recording).
#[tokio::test]
async fn every_endpoint_api_md_documents_exists() {
    let api_md = read("docs/api.md");
    let documented = documented_endpoints(&api_md);
    assert!(documented.len() >= 10, "{documented:?}");
    let doc = openapi();
    let s = common::in_process::server(None);
    for (method, path) in documented {
        if doc["paths"][&path].get(method.to_lowercase()).is_some() {
            continue;
        }
        assert_eq!(
            method, "GET",
            "docs/api.md documents `{method} {path}`, which the OpenAPI document lacks"
        );
        let req = Request::builder().uri(&path).body(Body::empty()).unwrap();
        let status = app(s.state.clone()).oneshot(req).await.unwrap().status();
        assert!(
            status.is_success(),
            "docs/api.md documents `GET {path}`: not in the OpenAPI document, and the router answers {status}"
        );
    }
}

#[test]
fn api_md_documents_every_websocket_message_event_and_mode() {
    let api_md = read("docs/api.md");
    let ws = section(&api_md, "WebSocket `/ws`");
    let first_cells: BTreeSet<&str> = table_rows(ws)
        .iter()
        .flat_map(|row| code_spans(row[0]))
        .collect();
    let spans: BTreeSet<&str> = code_spans(ws).into_iter().collect();
    let schemas = &openapi()["components"]["schemas"];
    for (schema, property, place) in [
        ("ServerMsg", "type", &first_cells),
        ("ClientMsg", "type", &first_cells),
        ("EventKind", "kind", &spans),
    ] {
        let mut found = BTreeSet::new();
        tags(&schemas[schema], property, &mut found);
        assert!(!found.is_empty(), "no {property} tags in {schema}");
        let missing: Vec<_> = found
            .iter()
            .filter(|t| !place.contains(t.as_str()))
            .collect();
        assert!(
            missing.is_empty(),
            "docs/api.md's WebSocket section lacks the {schema} {property}s {missing:?}"
        );
    }
    let all_spans: BTreeSet<&str> = code_spans(&api_md).into_iter().collect();
    for kind in ["Mode", "ControllerKind"] {
        let values = schemas[kind]["enum"].as_array().expect(kind);
        for v in values.iter().filter_map(Value::as_str) {
            assert!(
                all_spans.contains(v),
                "docs/api.md never names the {kind} `{v}`"
            );
        }
    }
}

/// The codes the server emits, read from its source: every `ErrorCode::Variant` named in
/// `server/src` (REST and WebSocket errors, loop and CAN faults), as its wire name. Codes the
/// enum holds but the server does not use yet are not emitted.
fn emitted_codes() -> BTreeSet<String> {
    let mut files = Vec::new();
    let mut dirs = vec![repo().join("server/src")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                files.push(p);
            }
        }
    }
    let wire: std::collections::BTreeMap<String, &str> = ErrorCode::ALL
        .iter()
        .map(|c| (format!("{c:?}"), c.as_str()))
        .collect();
    let mut codes = BTreeSet::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        for (i, _) in text.match_indices("ErrorCode::") {
            let after = &text[i + "ErrorCode::".len()..];
            let end = after
                .find(|c: char| !c.is_ascii_alphanumeric())
                .unwrap_or(after.len());
            if let Some(code) = wire.get(&after[..end]) {
                codes.insert((*code).to_owned());
            }
        }
    }
    codes
}

#[test]
fn api_md_lists_exactly_the_error_codes_the_server_emits() {
    let api_md = read("docs/api.md");
    let documented: BTreeSet<String> = table_rows(section(&api_md, "Error codes"))
        .iter()
        .flat_map(|row| code_spans(row[0]))
        .map(String::from)
        .collect();
    let emitted = emitted_codes();
    assert!(emitted.len() >= 20, "{emitted:?}");
    let undocumented: Vec<_> = emitted.difference(&documented).collect();
    let stale: Vec<_> = documented.difference(&emitted).collect();
    assert!(
        undocumented.is_empty() && stale.is_empty(),
        "docs/api.md's error codes: undocumented {undocumented:?}, not emitted {stale:?}"
    );
}

/// Every refusal of the gates the OpenAPI document lists is named in docs/api.md as
/// "STATUS `code`", and the document lists it on the routes the gates' rules say.
#[test]
fn api_md_names_every_gate_refusal_the_openapi_document_lists() {
    use axum::http::Method;
    let api_md = read("docs/api.md");
    let doc = openapi();
    let mut seen = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, op) in item.as_object().unwrap() {
            let m = Method::from_bytes(method.to_uppercase().as_bytes()).unwrap();
            for r in pneumarm_server::api::gates::refusals(&m, path) {
                let status = r.status.as_str();
                let described = op["responses"][status]["description"]
                    .as_str()
                    .unwrap_or_default();
                assert!(
                    described.contains(&format!("`{}`", r.code.as_str())),
                    "{method} {path}: the OpenAPI {status} does not name `{}`",
                    r.code.as_str()
                );
                seen.insert(format!("{status} `{}`", r.code.as_str()));
            }
        }
    }
    assert!(seen.len() >= 10, "{seen:?}");
    let missing: Vec<_> = seen
        .iter()
        .filter(|s| !api_md.contains(s.as_str()))
        .collect();
    assert!(missing.is_empty(), "docs/api.md never says {missing:?}");
}

/// Every key of a config as `section.key` paths, with its value; keys inside arrays of tables
/// (`[[muscle.stretch]]`) have no single value.
fn config_keys(prefix: &str, v: &Value, in_array: bool, out: &mut Vec<(String, Option<Value>)>) {
    match v {
        Value::Object(map) => {
            for (k, x) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                config_keys(&key, x, in_array, out);
            }
        }
        Value::Array(list) if list.first().is_some_and(Value::is_object) => {
            for x in list {
                config_keys(prefix, x, true, out);
            }
        }
        _ => out.push((prefix.to_owned(), (!in_array).then(|| v.clone()))),
    }
}

fn same_value(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1.0)
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same_value(p, q))
        }
        _ => a == b,
    }
}

#[test]
fn config_md_documents_every_key_of_the_built_in_arm_with_its_value() {
    let config_md = read("docs/config.md");
    // `| `key` | unit | arm.toml | valid | what |` rows.
    let rows: Vec<(String, String)> = table_rows(&config_md)
        .into_iter()
        .filter(|row| row.len() >= 5)
        .filter_map(|row| {
            let key = row[0].strip_prefix('`')?.strip_suffix('`')?;
            key.contains('.')
                .then(|| (key.to_owned(), row[2].to_owned()))
        })
        .collect();
    let cfg = serde_json::to_value(ArmConfig::builtin().unwrap()).unwrap();
    let mut keys = Vec::new();
    config_keys("", &cfg, false, &mut keys);
    assert!(keys.len() > 50, "{}", keys.len());
    let mut problems = Vec::new();
    for (key, value) in &keys {
        let Some((_, cell)) = rows.iter().find(|(k, _)| k == key) else {
            problems.push(format!("`{key}` is not documented"));
            continue;
        };
        let expected = match value {
            None => "per row".to_owned(),
            Some(Value::Null) => "absent".to_owned(),
            Some(v) => format!("`{v}`"),
        };
        let ok = match value {
            Some(v) if !v.is_null() => cell
                .strip_prefix('`')
                .and_then(|c| c.strip_suffix('`'))
                .and_then(|c| serde_json::from_str::<Value>(c).ok())
                .is_some_and(|doc| same_value(&doc, v)),
            _ => *cell == expected,
        };
        if !ok {
            problems.push(format!(
                "`{key}`: arm.toml column says {cell}, the built-in arm {expected}"
            ));
        }
    }
    for (key, _) in &rows {
        if !keys.iter().any(|(k, _)| k == key) {
            problems.push(format!("`{key}` is documented but is no key of the config"));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/config.md:\n{}",
        problems.join("\n")
    );
}

/// Text files of the repository that may name other files (sources, docs, configs, scripts).
fn text_files() -> Vec<PathBuf> {
    let skip = ["target", "node_modules", "web-dist"];
    let mut files = Vec::new();
    let mut dirs = vec![repo()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            if name.starts_with('.') || skip.contains(&name.as_str()) {
                continue;
            }
            if p.is_dir() {
                dirs.push(p);
            } else if ["rs", "md", "toml", "js", "py", "sh", "html", "json"]
                .iter()
                .any(|x| p.extension().is_some_and(|e| e == *x))
                && name != "package-lock.json"
            {
                files.push(p);
            }
        }
    }
    files
}

#[test]
fn every_repository_path_the_code_and_docs_name_exists() {
    let tops = [
        "shared/",
        "server/",
        "frontend/",
        "tests/",
        "assets/",
        "docs/",
        "scripts/",
        "xtask/",
    ];
    let path_char = |c: char| c.is_ascii_alphanumeric() || "_.-/".contains(c);
    let files = text_files();
    assert!(files.len() > 100, "{}", files.len());
    let mut dead = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap_or_default();
        for top in tops {
            for (i, _) in text.match_indices(top) {
                if text[..i].chars().next_back().is_some_and(path_char) {
                    continue; // part of a longer path (`../shared/`, `src/tests/`)
                }
                let rest = &text[i..];
                let len = rest.find(|c: char| !path_char(c)).unwrap_or(rest.len());
                let path = rest[..len].trim_end_matches(['.', '-']);
                // `shared/src/{a,b}.rs` and generated folders are not single paths.
                let generated = ["node_modules", "target/", "web-dist"];
                if rest[len..].starts_with('{') || generated.iter().any(|g| path.contains(g)) {
                    continue;
                }
                if !repo().join(path).exists() {
                    let rel = f.strip_prefix(repo()).unwrap_or(f).display().to_string();
                    dead.push(format!("{rel}: {path}"));
                }
            }
        }
    }
    dead.sort();
    dead.dedup();
    assert!(
        dead.is_empty(),
        "names of files that do not exist:\n{}",
        dead.join("\n")
    );
}
