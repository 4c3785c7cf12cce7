//! Shared-secret bearer authentication: every RPC except health checking carries
//! `authorization: Bearer <token>` when the coordinator was started with a token.
//!
//! The token is compared in constant time (SHA-256 digests of both sides compared with `subtle`, so
//! neither content nor length leaks through timing), and never appears in `Debug` output or logs.

use std::sync::Arc;

use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::{Request, Status};

/// Why a token was refused before use.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TokenError {
    /// Empty after trimming.
    #[error("the token is empty")]
    Empty,
    /// Not printable ASCII (it travels in an HTTP/2 header).
    #[error("the token must be printable ASCII without spaces")]
    NotPrintable,
    /// The token file could not be read.
    #[error("cannot read the token file {path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}

/// The fewest characters of a token a coordinator or dashboard accepts to require (a one-character token
/// is guessed at once); `openssl rand -hex 16` makes one of 32.
pub const MIN_SERVER_TOKEN_CHARS: usize = 16;

/// A shared secret. `Debug` prints `Token(<redacted>)`.
#[derive(Clone)]
pub struct Token {
    secret: Arc<str>,
    digest: [u8; 32],
}

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(<redacted>)")
    }
}

impl Token {
    /// A token from its text (surrounding whitespace is ignored).
    pub fn new(secret: &str) -> Result<Token, TokenError> {
        let secret = secret.trim();
        if secret.is_empty() {
            return Err(TokenError::Empty);
        }
        if !secret.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(TokenError::NotPrintable);
        }
        Ok(Token { secret: secret.into(), digest: Sha256::digest(secret.as_bytes()).into() })
    }

    /// A token read from a file (a trailing newline is ignored).
    pub fn from_file(path: &std::path::Path) -> Result<Token, TokenError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| TokenError::File { path: path.display().to_string(), reason: e.to_string() })?;
        Token::new(&text)
    }

    /// What makes it too weak for a server to require (fewer than [`MIN_SERVER_TOKEN_CHARS`]
    /// characters), to follow "the token …" in a refusal; `None` if it will do. A server checks this at
    /// start; a client presents whatever it was given.
    pub fn weakness(&self) -> Option<String> {
        (self.secret.len() < MIN_SERVER_TOKEN_CHARS).then(|| {
            format!("must have at least {MIN_SERVER_TOKEN_CHARS} characters (`openssl rand -hex 16` makes one)")
        })
    }

    /// Whether `presented` is this token, in time independent of both.
    pub fn matches(&self, presented: &[u8]) -> bool {
        let digest: [u8; 32] = Sha256::digest(presented).into();
        bool::from(self.digest.ct_eq(&digest))
    }
}

/// A worker's session secret: 128 bits from the operating system's CSPRNG, hex-encoded, that `Register`
/// hands out and every later worker call presents. `Debug` prints `SessionSecret(<redacted>)`.
#[derive(Clone)]
pub struct SessionSecret(Arc<str>);

impl std::fmt::Debug for SessionSecret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SessionSecret(<redacted>)")
    }
}

impl SessionSecret {
    /// A fresh secret.
    pub fn generate() -> Result<SessionSecret, getrandom::Error> {
        random_hex(16).map(|hex| SessionSecret(hex.into()))
    }

    /// A secret as received on the wire.
    pub fn from_wire(text: &str) -> SessionSecret {
        SessionSecret(text.into())
    }

    /// The text to send.
    pub fn expose(&self) -> &str {
        &self.0
    }

    /// Whether `presented` is this secret, in time independent of both.
    pub fn matches(&self, presented: &SessionSecret) -> bool {
        let (a, b): ([u8; 32], [u8; 32]) =
            (Sha256::digest(self.0.as_bytes()).into(), Sha256::digest(presented.0.as_bytes()).into());
        bool::from(a.ct_eq(&b))
    }
}

/// `bytes` random bytes from the operating system's CSPRNG, hex-encoded (for secrets and unguessable ids).
pub fn random_hex(bytes: usize) -> Result<String, getrandom::Error> {
    let mut buffer = vec![0u8; bytes];
    getrandom::fill(&mut buffer)?;
    Ok(buffer.iter().map(|b| format!("{b:02x}")).collect())
}

/// Adds the bearer token, if any, to every outgoing request.
#[derive(Clone, Default)]
pub struct ClientAuth(Option<MetadataValue<Ascii>>);

impl std::fmt::Debug for ClientAuth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() { "ClientAuth(<redacted>)" } else { "ClientAuth(none)" })
    }
}

impl ClientAuth {
    /// Sends `token` (or nothing).
    pub fn new(token: Option<&Token>) -> ClientAuth {
        ClientAuth(token.and_then(|t| {
            let mut value: MetadataValue<Ascii> = format!("Bearer {}", t.secret).parse().ok()?;
            value.set_sensitive(true);
            Some(value)
        }))
    }
}

impl Interceptor for ClientAuth {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(value) = &self.0 {
            request.metadata_mut().insert("authorization", value.clone());
        }
        Ok(request)
    }
}

/// Refuses requests without the right bearer token with `UNAUTHENTICATED` (accepts all without a token).
#[derive(Clone, Debug, Default)]
pub struct ServerAuth(Option<Token>);

impl ServerAuth {
    /// Requires `token` (or nothing).
    pub fn new(token: Option<Token>) -> ServerAuth {
        ServerAuth(token)
    }
}

impl Interceptor for ServerAuth {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let Some(token) = &self.0 else { return Ok(request) };
        match request.metadata().get("authorization") {
            None => Err(Status::unauthenticated("missing bearer token; pass --token-file FILE or set EVOADAPT_TOKEN")),
            Some(value) => match value.as_bytes().strip_prefix(b"Bearer ") {
                Some(presented) if token.matches(presented) => Ok(request),
                _ => Err(Status::unauthenticated("invalid bearer token")),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_validated_compared_and_redacted() {
        assert_eq!(Token::new("  ").err(), Some(TokenError::Empty));
        assert_eq!(Token::new("a b").err(), Some(TokenError::NotPrintable));
        let t = Token::new("s3cret\n").expect("valid");
        assert!(t.matches(b"s3cret"));
        assert!(!t.matches(b"s3cre"));
        assert!(!t.matches(b"s3cret!"));
        assert_eq!(format!("{t:?}"), "Token(<redacted>)");
        assert!(!format!("{:?}", ClientAuth::new(Some(&t))).contains("s3cret"));
        assert!(!format!("{:?}", ServerAuth::new(Some(t))).contains("s3cret"));
    }

    #[test]
    fn session_secrets_are_random_compared_and_redacted() {
        let (a, b) = (SessionSecret::generate().expect("os rng"), SessionSecret::generate().expect("os rng"));
        assert_eq!(a.expose().len(), 32, "128 bits, hex");
        assert!(!a.matches(&b), "two secrets differ");
        assert!(a.matches(&SessionSecret::from_wire(a.expose())));
        assert_eq!(format!("{a:?}"), "SessionSecret(<redacted>)");
    }

    #[test]
    fn server_checks_the_header() {
        let token = Token::new("abc").expect("valid");
        let mut server = ServerAuth::new(Some(token.clone()));
        assert_eq!(server.call(Request::new(())).expect_err("missing").code(), tonic::Code::Unauthenticated);
        let mut wrong = ClientAuth::new(Some(&Token::new("abd").expect("valid")));
        let request = wrong.call(Request::new(())).expect("added");
        assert_eq!(server.call(request).expect_err("wrong").code(), tonic::Code::Unauthenticated);
        let mut right = ClientAuth::new(Some(&token));
        assert!(server.call(right.call(Request::new(())).expect("added")).is_ok());
        assert!(ServerAuth::new(None).call(Request::new(())).is_ok());
    }
}
