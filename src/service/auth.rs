//! Access control (api/service.md "Access control"): bearer tokens and their secrets, the
//! caller of a request, and which role each route needs.
//!
//! A token is `rsk_<id>_<secret>`: a public id (16 hex digits) naming the stored row and a
//! secret of 256 bits from the operating system's random source (64 hex digits). Only the
//! SHA-256 of the secret is stored; a presented token is looked up by its id and its secret's
//! digest compared with the stored one in constant time, so neither the lookup nor the
//! comparison leaks how much of a guess was right. A fast hash suffices because the secret is
//! uniformly random (there is nothing to brute-force below 2^256); slow password hashes guard
//! low-entropy secrets.

use std::net::SocketAddr;

use axum::http::Method;
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

use super::store::{NewToken, Role, Store, StoreResult, TokenQuotas, TokenRecord};

/// Whether requests must carry a token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuthMode {
    /// Every request is the anonymous administrator (no owners are recorded).
    None,
    /// Every route but the public ones needs a valid token of a sufficient role.
    Tokens,
}

impl AuthMode {
    pub fn as_str(self) -> &'static str {
        match self {
            AuthMode::None => "none",
            AuthMode::Tokens => "tokens",
        }
    }
}

/// The `auth` setting: `"auto"` (tokens unless the listen address is loopback), `"tokens"`
/// or `"none"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AuthSetting {
    Auto,
    Tokens,
    None,
}

impl AuthSetting {
    /// The mode for a server listening on `listen` (`host:port`). `Auto` is `Tokens` unless
    /// every address the host names is a loopback address (`127.0.0.0/8`, `::1`,
    /// `localhost`); an address that does not parse counts as a network address.
    pub fn mode_for(self, listen: &str) -> AuthMode {
        match self {
            AuthSetting::Tokens => AuthMode::Tokens,
            AuthSetting::None => AuthMode::None,
            AuthSetting::Auto if is_loopback(listen) => AuthMode::None,
            AuthSetting::Auto => AuthMode::Tokens,
        }
    }
}

/// Whether `listen` (`host:port`) binds loopback addresses only.
pub fn is_loopback(listen: &str) -> bool {
    if let Ok(addr) = listen.parse::<SocketAddr>() {
        return addr.ip().is_loopback();
    }
    let host = listen.rsplit_once(':').map_or(listen, |(h, _)| h);
    host.eq_ignore_ascii_case("localhost")
}

/// The prefix of every token; it lets secret scanners recognize a leaked one.
pub const TOKEN_PREFIX: &str = "rsk_";
const ID_HEX_DIGITS: usize = 16;
const SECRET_BYTES: usize = 32;

/// A freshly made token: its id and the bearer string shown once to its holder.
pub struct TokenSecret {
    pub id: String,
    pub bearer: String,
    /// Lower-case hex SHA-256 of the secret part (what is stored).
    pub secret_sha256: String,
}

fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    let mut s = String::with_capacity(2 * bytes.len());
    for b in bytes {
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// Lower-case hex SHA-256 of `secret`.
pub fn sha256_hex(secret: &str) -> String {
    hex(&Sha256::digest(secret.as_bytes()))
}

/// Why a token could not be made, or an expiry not read.
#[derive(Debug, thiserror::Error)]
pub enum TokenError {
    /// The operating system's random source failed.
    #[error("random source: {0}")]
    RandomSource(getrandom::Error),
    /// The name is not 1 to 64 characters of `A-Z a-z 0-9 . _ @ -`.
    #[error("a token name is 1 to 64 characters of letters, digits and . _ @ -")]
    Name,
    /// A quota out of its range (`field` names it).
    #[error("{field} {message}")]
    Quota {
        field: &'static str,
        message: String,
    },
    /// The store refused the token.
    #[error("storing the token: {0}")]
    Store(sqlx::Error),
    /// The expiry is neither a duration nor a UTC date or time.
    #[error(
        "expected a duration (90d, 12h, 30m, 45s, 2w) or a UTC date or time \
         (2027-01-31, 2027-01-31T12:00:00Z), got {0:?}"
    )]
    Expiry(String),
    /// The expiry lies in the past.
    #[error("{0} is in the past")]
    ExpiryPast(String),
}

/// A new id and secret from the operating system's random source.
pub fn new_token_secret() -> Result<TokenSecret, TokenError> {
    let mut id = [0u8; ID_HEX_DIGITS / 2];
    let mut secret = [0u8; SECRET_BYTES];
    getrandom::fill(&mut id).map_err(TokenError::RandomSource)?;
    getrandom::fill(&mut secret).map_err(TokenError::RandomSource)?;
    let (id, secret) = (hex(&id), hex(&secret));
    Ok(TokenSecret {
        bearer: format!("{TOKEN_PREFIX}{id}_{secret}"),
        secret_sha256: sha256_hex(&secret),
        id,
    })
}

/// The id and secret of a bearer string of the token format, `None` for anything else.
pub fn split_bearer(bearer: &str) -> Option<(&str, &str)> {
    let rest = bearer.strip_prefix(TOKEN_PREFIX)?;
    let (id, secret) = rest.split_once('_')?;
    let hex_of_len = |s: &str, n: usize| {
        s.len() == n && s.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
    };
    (hex_of_len(id, ID_HEX_DIGITS) && hex_of_len(secret, 2 * SECRET_BYTES)).then_some((id, secret))
}

/// Whether `secret` has the stored digest, compared in constant time.
pub fn secret_matches(secret: &str, stored_sha256: &str) -> bool {
    let digest = sha256_hex(secret);
    digest.len() == stored_sha256.len()
        && bool::from(digest.as_bytes().ct_eq(stored_sha256.as_bytes()))
}

/// Who makes a request: the owner recorded on what it creates, its role and quotas.
#[derive(Debug, Clone, PartialEq)]
pub struct Caller {
    /// The token's name; `None` with `auth = "none"`.
    pub owner: Option<String>,
    pub role: Role,
    /// The token's id; `None` with `auth = "none"`.
    pub token_id: Option<String>,
    pub quotas: TokenQuotas,
}

impl Caller {
    /// The caller of every request when `auth = "none"`: the anonymous administrator.
    pub fn open() -> Caller {
        Caller {
            owner: None,
            role: Role::Admin,
            token_id: None,
            quotas: TokenQuotas::default(),
        }
    }

    /// Whether the caller may cancel or delete something owned by `owner`: an admin always; a
    /// submitter when it is its own.
    pub fn may_change(&self, owner: Option<&str>) -> bool {
        match self.role {
            Role::Admin => true,
            Role::Submit => self.owner.is_some() && self.owner.as_deref() == owner,
            Role::Read => false,
        }
    }
}

/// What a route needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// No token (health check, documentation).
    Public,
    /// A token of at least this role.
    Role(Role),
}

/// The access rule of a documented route (its method and path template). Routes that create
/// need `submit`; `DELETE` routes need `submit` and the handler checks ownership
/// ([`Caller::may_change`]); the token routes need `admin`; other GETs and the control queries
/// need `read`. A route not listed needs `admin` (closed by default).
pub fn access_of(method: &Method, route: &str) -> Access {
    use Access::{Public, Role as R};
    match (method.as_str(), route) {
        ("GET", "/healthz") => Public,
        (_, r) if r.starts_with("/v1/tokens") => R(Role::Admin),
        ("POST", "/v1/jobs" | "/v1/libraries" | "/v1/libraries/import" | "/v1/plan") => {
            R(Role::Submit)
        }
        ("DELETE", _) => R(Role::Submit),
        ("POST", "/v1/primitives/{id}/control" | "/v1/plans/{id}/control") => R(Role::Read),
        ("GET", _) => R(Role::Read),
        _ => R(Role::Admin),
    }
}

/// Why a request's credentials were refused (all answered 401).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AuthError {
    #[error("this route needs a token: send Authorization: Bearer rsk_…")]
    Missing,
    #[error(
        "the Authorization header must be \"Bearer <token>\" with a token of the form rsk_<id>_<secret>"
    )]
    Malformed,
    #[error("the token is not known")]
    Unknown,
    #[error("the token was revoked")]
    Revoked,
    #[error("the token expired")]
    Expired,
}

impl AuthError {
    /// The RFC 6750 `error` attribute of `WWW-Authenticate`.
    pub fn code(&self) -> &'static str {
        match self {
            AuthError::Missing => "",
            AuthError::Malformed => "invalid_request",
            _ => "invalid_token",
        }
    }
}

/// The caller presenting `authorization` (the header's value, if any) at `now_ms`.
pub async fn authenticate(
    store: &Store,
    authorization: Option<&[u8]>,
    now_ms: i64,
) -> StoreResult<Result<Caller, AuthError>> {
    let Some(value) = authorization else {
        return Ok(Err(AuthError::Missing));
    };
    let Some(bearer) = std::str::from_utf8(value).ok().and_then(|v| {
        let (scheme, rest) = v.trim().split_once(' ')?;
        scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim())
    }) else {
        return Ok(Err(AuthError::Malformed));
    };
    let Some((id, secret)) = split_bearer(bearer) else {
        return Ok(Err(AuthError::Malformed));
    };
    let Some(token) = store.token(id).await? else {
        return Ok(Err(AuthError::Unknown));
    };
    if !secret_matches(secret, &token.secret_sha256) {
        return Ok(Err(AuthError::Unknown));
    }
    if token.revoked {
        return Ok(Err(AuthError::Revoked));
    }
    if token.expires_at_ms.is_some_and(|t| t <= now_ms) {
        return Ok(Err(AuthError::Expired));
    }
    Ok(Ok(Caller {
        owner: Some(token.record.name),
        role: token.record.role,
        token_id: Some(token.record.id),
        quotas: token.record.quotas,
    }))
}

/// Checks a token name: 1 to 64 characters of `A-Z a-z 0-9 . _ @ -`.
pub fn check_token_name(name: &str) -> Result<(), TokenError> {
    let ok = (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'@' | b'-'));
    if ok { Ok(()) } else { Err(TokenError::Name) }
}

/// Checks quotas: each given limit at least 1 (and at most 10^9).
pub fn check_quotas(q: &TokenQuotas) -> Result<(), (&'static str, String)> {
    for (field, v) in [
        ("max_queued_jobs", q.max_queued_jobs),
        ("max_running_jobs", q.max_running_jobs),
        ("requests_per_minute", q.requests_per_minute),
    ] {
        if let Some(v) = v
            && !(1..=1_000_000_000).contains(&v)
        {
            return Err((field, format!("must be between 1 and 10^9, got {v}")));
        }
    }
    Ok(())
}

/// Makes and stores a token; answers its record and the bearer string (shown once).
pub async fn issue_token(
    store: &Store,
    name: &str,
    role: Role,
    expires_at_ms: Option<i64>,
    quotas: TokenQuotas,
) -> Result<(TokenRecord, String), TokenError> {
    check_token_name(name)?;
    check_quotas(&quotas).map_err(|(field, message)| TokenError::Quota { field, message })?;
    let secret = new_token_secret()?;
    let record = store
        .insert_token(&NewToken {
            id: secret.id,
            name: name.to_string(),
            role,
            secret_sha256: secret.secret_sha256,
            expires_at_ms,
            quotas,
        })
        .await
        .map_err(TokenError::Store)?;
    Ok((record, secret.bearer))
}

/// An expiry given as a duration from `now_ms` (`90d`, `12h`, `30m`, `45s`, `2w`) or a UTC
/// date or time (`2027-01-31`, `2027-01-31T12:00:00Z`); milliseconds since 1970-01-01.
pub fn parse_expiry(text: &str, now_ms: i64) -> Result<i64, TokenError> {
    let text = text.trim();
    let bad = || TokenError::Expiry(text.to_string());
    if let Some(unit) = text.chars().last().filter(|c| c.is_ascii_alphabetic())
        && text.len() > 1
        && text[..text.len() - 1].bytes().all(|b| b.is_ascii_digit())
    {
        let n: i64 = text[..text.len() - 1].parse().map_err(|_| bad())?;
        let unit_ms: i64 = match unit {
            's' => 1_000,
            'm' => 60_000,
            'h' => 3_600_000,
            'd' => 86_400_000,
            'w' => 604_800_000,
            _ => return Err(bad()),
        };
        let ms = n
            .checked_mul(unit_ms)
            .and_then(|d| now_ms.checked_add(d))
            .filter(|_| n > 0)
            .ok_or_else(bad)?;
        return Ok(ms);
    }
    let (date, time) = match text.split_once('T') {
        Some((d, t)) => (d, Some(t.strip_suffix('Z').ok_or_else(bad)?)),
        None => (text, None),
    };
    let parts: Vec<&str> = date.split('-').collect();
    let [y, m, d] = parts[..] else {
        return Err(bad());
    };
    let num = |s: &str, digits: usize| -> Result<i64, TokenError> {
        if s.len() == digits && s.bytes().all(|b| b.is_ascii_digit()) {
            s.parse().map_err(|_| bad())
        } else {
            Err(bad())
        }
    };
    let days = super::store::days_from_civil(num(y, 4)?, num(m, 2)?, num(d, 2)?).ok_or_else(bad)?;
    let seconds = match time {
        None => 0,
        Some(t) => {
            let parts: Vec<&str> = t.split(':').collect();
            let [h, mi, s] = parts[..] else {
                return Err(bad());
            };
            let (h, mi, s) = (num(h, 2)?, num(mi, 2)?, num(s, 2)?);
            if h > 23 || mi > 59 || s > 59 {
                return Err(bad());
            }
            h * 3600 + mi * 60 + s
        }
    };
    let ms = (days * 86_400 + seconds) * 1000;
    if ms <= now_ms {
        return Err(TokenError::ExpiryPast(text.to_string()));
    }
    Ok(ms)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// FIPS 180-2 test vectors (appendix B.1, "abc") and the empty string.
    #[test]
    fn sha256_matches_the_standard_vectors() {
        assert_eq!(
            sha256_hex("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert_eq!(
            sha256_hex(""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
    }

    #[test]
    fn secrets_are_fresh_well_formed_and_verify_only_themselves() {
        let a = new_token_secret().unwrap();
        let b = new_token_secret().unwrap();
        assert_ne!(a.bearer, b.bearer);
        assert_ne!(a.id, b.id);
        let (id, secret) = split_bearer(&a.bearer).unwrap();
        assert_eq!(id, a.id);
        assert_eq!(secret.len(), 64);
        assert!(secret_matches(secret, &a.secret_sha256));
        assert!(!secret_matches(secret, &b.secret_sha256));
        // One flipped digit, a truncated digest, the digest itself as the secret.
        let mut flipped = secret.to_string().into_bytes();
        flipped[10] = if flipped[10] == b'0' { b'1' } else { b'0' };
        assert!(!secret_matches(
            std::str::from_utf8(&flipped).unwrap(),
            &a.secret_sha256
        ));
        assert!(!secret_matches(secret, &a.secret_sha256[..63]));
        assert!(!secret_matches(&a.secret_sha256, &a.secret_sha256));
        for bad in [
            "",
            "rsk_",
            &a.bearer[..a.bearer.len() - 1],
            &a.bearer.to_uppercase(),
            &a.bearer.replacen("rsk_", "rsx_", 1),
            &format!("{}0", a.bearer),
        ] {
            assert_eq!(split_bearer(bad), None, "{bad}");
        }
    }

    #[test]
    fn access_rules() {
        let get = Method::GET;
        assert_eq!(access_of(&get, "/healthz"), Access::Public);
        assert_eq!(access_of(&get, "/metrics"), Access::Role(Role::Read));
        assert_eq!(access_of(&get, "/v1/tokens"), Access::Role(Role::Admin));
        assert_eq!(
            access_of(&Method::POST, "/v1/jobs"),
            Access::Role(Role::Submit)
        );
        assert_eq!(
            access_of(&Method::POST, "/v1/plans/{id}/control"),
            Access::Role(Role::Read)
        );
        assert_eq!(
            access_of(&Method::DELETE, "/v1/jobs/{id}"),
            Access::Role(Role::Submit)
        );
        assert_eq!(
            access_of(&Method::PUT, "/v1/jobs/{id}"),
            Access::Role(Role::Admin)
        );
        assert_eq!(
            access_of(&Method::POST, "/v1/unknown"),
            Access::Role(Role::Admin)
        );
    }

    #[test]
    fn ownership() {
        let alice = Caller {
            owner: Some("alice".into()),
            role: Role::Submit,
            token_id: Some("x".into()),
            quotas: TokenQuotas::default(),
        };
        assert!(alice.may_change(Some("alice")));
        assert!(!alice.may_change(Some("bob")));
        assert!(!alice.may_change(None));
        let reader = Caller {
            role: Role::Read,
            ..alice.clone()
        };
        assert!(!reader.may_change(Some("alice")));
        let admin = Caller {
            role: Role::Admin,
            ..alice
        };
        assert!(admin.may_change(Some("bob")) && admin.may_change(None));
        assert!(Caller::open().may_change(None));
    }

    #[test]
    fn loopback_addresses() {
        for a in [
            "127.0.0.1:8080",
            "127.1.2.3:0",
            "[::1]:80",
            "localhost:8080",
        ] {
            assert!(is_loopback(a), "{a}");
            assert_eq!(AuthSetting::Auto.mode_for(a), AuthMode::None);
        }
        for a in [
            "0.0.0.0:8080",
            "[::]:80",
            "10.0.0.5:1",
            "example.com:80",
            "garbage",
        ] {
            assert!(!is_loopback(a), "{a}");
            assert_eq!(AuthSetting::Auto.mode_for(a), AuthMode::Tokens);
            assert_eq!(AuthSetting::None.mode_for(a), AuthMode::None);
        }
        assert_eq!(
            AuthSetting::Tokens.mode_for("127.0.0.1:1"),
            AuthMode::Tokens
        );
    }

    #[test]
    fn expiries() {
        let now = 1_800_000_000_000; // 2027-01-15T08:00:00Z
        assert_eq!(parse_expiry("90d", now).ok(), Some(now + 90 * 86_400_000));
        assert_eq!(parse_expiry("12h", now).ok(), Some(now + 12 * 3_600_000));
        assert_eq!(parse_expiry("30m", now).ok(), Some(now + 1_800_000));
        assert_eq!(parse_expiry("45s", now).ok(), Some(now + 45_000));
        assert_eq!(parse_expiry("2w", now).ok(), Some(now + 2 * 604_800_000));
        // 2027-01-31: 20,849 days after 1970-01-01.
        assert_eq!(
            parse_expiry("2027-01-31", now).ok(),
            Some(20_849 * 86_400_000)
        );
        assert_eq!(
            parse_expiry("2027-01-31T12:30:15Z", now).ok(),
            Some(20_849 * 86_400_000 + (12 * 3600 + 30 * 60 + 15) * 1000)
        );
        assert_eq!(
            super::super::store::rfc3339_of_ms(20_849 * 86_400_000),
            "2027-01-31T00:00:00.000Z"
        );
        for bad in [
            "",
            "0d",
            "-1d",
            "3y",
            "d",
            "2027-02-30",
            "2027-1-31",
            "2027-01-31T25:00:00Z",
            "2027-01-31T12:00:00",
            "1999-01-01",
            "99999999999999999999d",
        ] {
            assert!(parse_expiry(bad, now).is_err(), "{bad}");
        }
    }
}
