//! Who is asking: API tokens mapped to owner names, or one local owner.
//!
//! Tokens come from `--tokens FILE` or the `SOILBIN_TOKENS` environment variable, in one
//! format: entries `TOKEN=OWNER`, one per line (a file) or separated by commas (the
//! variable); blank lines and lines starting with `#` are ignored. A token is 8 to 256
//! printable characters without spaces, `=` or `,`; an owner name is 1 to 64 letters, digits,
//! `_`, `-` or `.`. Clients send `Authorization: Bearer TOKEN` (or `?access_token=TOKEN`,
//! for the browser's `EventSource`, which cannot set headers).

use super::error::ApiError;
use axum::http::{HeaderMap, StatusCode};
use std::collections::HashMap;

/// The owner of requests when the service runs without tokens.
pub const LOCAL_OWNER: &str = "local";

/// How requests are attributed to owners.
#[derive(Clone, Debug, PartialEq)]
pub enum Auth {
    /// No tokens: every request is the local owner's (or names its owner in the body).
    Anonymous,
    /// Tokens: each request must carry one.
    Tokens(Vec<(String, String)>),
}

/// True for a valid owner name.
pub fn valid_owner(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}

impl Auth {
    /// Parse token entries (the format in the module documentation). `origin` names the
    /// source in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Auth, String> {
        let mut out: Vec<(String, String)> = Vec::new();
        for (n, raw) in text.split(['\n', ',']).enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let Some((tok, owner)) = line.split_once('=') else {
                return Err(format!(
                    "{origin}: entry {} is not TOKEN=OWNER: `{}`",
                    n + 1,
                    redact(line)
                ));
            };
            let (tok, owner) = (tok.trim(), owner.trim());
            if tok.len() < 8
                || tok.len() > 256
                || !tok
                    .chars()
                    .all(|c| c.is_ascii_graphic() && c != '=' && c != ',')
            {
                return Err(format!(
                    "{origin}: entry {}: a token must be 8 to 256 printable characters without spaces, `=` or `,`",
                    n + 1
                ));
            }
            if !valid_owner(owner) {
                return Err(format!(
                    "{origin}: entry {}: owner `{owner}` must be 1 to 64 letters, digits, `_`, `-` or `.`",
                    n + 1
                ));
            }
            if out.iter().any(|(t, _)| t == tok) {
                return Err(format!(
                    "{origin}: entry {}: a token is listed twice",
                    n + 1
                ));
            }
            out.push((tok.to_string(), owner.to_string()));
        }
        if out.is_empty() {
            return Err(format!("{origin}: no tokens"));
        }
        Ok(Auth::Tokens(out))
    }

    /// True when requests need tokens.
    pub fn required(&self) -> bool {
        matches!(self, Auth::Tokens(_))
    }

    /// The owner a request acts for: from its token, or None without tokens (the body's
    /// `owner` or [`LOCAL_OWNER`] then). 401 with tokens and no valid one.
    pub fn owner(
        &self,
        headers: &HeaderMap,
        query_token: Option<&str>,
    ) -> Result<Option<String>, ApiError> {
        let Auth::Tokens(list) = self else {
            return Ok(None);
        };
        let header = headers
            .get(axum::http::header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| {
                v.strip_prefix("Bearer ")
                    .or_else(|| v.strip_prefix("bearer "))
            })
            .map(str::trim);
        let Some(tok) = header.or(query_token) else {
            return Err(unauthorized(
                "this service needs an API token: send `Authorization: Bearer TOKEN`",
            ));
        };
        // Compare against every token in constant time per entry.
        let mut found = None;
        for (t, o) in list {
            if ct_eq(t.as_bytes(), tok.as_bytes()) {
                found = Some(o.clone());
            }
        }
        found
            .map(Some)
            .ok_or_else(|| unauthorized("the API token is not valid"))
    }
}

fn unauthorized(msg: &str) -> ApiError {
    ApiError::new(StatusCode::UNAUTHORIZED, msg).field("Authorization")
}

fn ct_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn redact(line: &str) -> String {
    let n = line.chars().count();
    if n <= 4 {
        "****".into()
    } else {
        format!("{}****", line.chars().take(2).collect::<String>())
    }
}

/// Owners by token, for the operator's start-up message.
pub fn owners(auth: &Auth) -> Vec<String> {
    match auth {
        Auth::Anonymous => vec![LOCAL_OWNER.to_string()],
        Auth::Tokens(list) => {
            let mut m: HashMap<&str, ()> = HashMap::new();
            let mut v = Vec::new();
            for (_, o) in list {
                if m.insert(o, ()).is_none() {
                    v.push(o.clone());
                }
            }
            v
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_both_forms() {
        let a = Auth::parse("# team\nabcdefgh1=ann\n\n  zyxwvuts2 = bob \n", "f").expect("ok");
        assert_eq!(
            a,
            Auth::Tokens(vec![
                ("abcdefgh1".into(), "ann".into()),
                ("zyxwvuts2".into(), "bob".into())
            ])
        );
        let b = Auth::parse("abcdefgh1=ann,zyxwvuts2=bob", "env").expect("ok");
        assert_eq!(a, b);
        assert!(Auth::parse("short=ann", "f").is_err());
        assert!(Auth::parse("abcdefgh1=a b", "f").is_err());
        assert!(Auth::parse("abcdefgh1", "f").is_err());
        assert!(Auth::parse("", "f").is_err());
    }

    #[test]
    fn bearer_tokens() {
        let a = Auth::parse("abcdefgh1=ann", "f").expect("ok");
        let mut h = HeaderMap::new();
        assert_eq!(
            a.owner(&h, None).map_err(|e| e.status),
            Err(StatusCode::UNAUTHORIZED)
        );
        h.insert("authorization", "Bearer abcdefgh1".parse().expect("header"));
        assert_eq!(a.owner(&h, None).ok().flatten().as_deref(), Some("ann"));
        assert_eq!(
            a.owner(&HeaderMap::new(), Some("abcdefgh1"))
                .ok()
                .flatten()
                .as_deref(),
            Some("ann")
        );
        assert!(a.owner(&HeaderMap::new(), Some("abcdefgh2")).is_err());
    }
}
