//! TLS (rustls) for the gRPC connection: a server certificate, optionally a client CA for mutual TLS, and
//! the client side that trusts a CA and may present its own certificate. Key material never appears in
//! `Debug` output.

use std::path::Path;

use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity, ServerTlsConfig};

/// The subject (`CN=…, O=…`) of the certificate the client of `request` presented under mutual TLS;
/// `None` without TLS, without a client certificate, or if it does not parse (rustls has verified it
/// against the client CA before any request arrives).
pub fn client_subject<T>(request: &tonic::Request<T>) -> Option<String> {
    let certificates = request.peer_certs()?;
    let (_, certificate) = x509_parser::parse_x509_certificate(certificates.first()?.as_ref()).ok()?;
    Some(certificate.subject().to_string())
}

/// Why TLS settings or an endpoint could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TlsError {
    /// A PEM file could not be read.
    #[error("cannot read {what} {path}: {reason}")]
    File {
        /// Which file it was (certificate, key, CA).
        what: &'static str,
        /// The path.
        path: String,
        /// Why.
        reason: String,
    },
    /// The address or the TLS settings are unusable.
    #[error("{0}")]
    Invalid(String),
}

fn read(path: &Path, what: &'static str) -> Result<Vec<u8>, TlsError> {
    std::fs::read(path).map_err(|e| TlsError::File { what, path: path.display().to_string(), reason: e.to_string() })
}

/// PEM bytes of a private key; `Debug` is redacted.
#[derive(Clone)]
struct KeyPem(Vec<u8>);

impl std::fmt::Debug for KeyPem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("KeyPem(<redacted>)")
    }
}

/// The coordinator's TLS settings.
#[derive(Debug, Clone)]
pub struct ServerTls {
    cert: Vec<u8>,
    key: KeyPem,
    client_ca: Option<Vec<u8>>,
}

impl ServerTls {
    /// Reads a PEM certificate chain and key, and optionally a CA whose certificates clients must present.
    pub fn from_files(cert: &Path, key: &Path, client_ca: Option<&Path>) -> Result<ServerTls, TlsError> {
        Ok(ServerTls {
            cert: read(cert, "TLS certificate")?,
            key: KeyPem(read(key, "TLS key")?),
            client_ca: client_ca.map(|p| read(p, "client CA")).transpose()?,
        })
    }

    /// Whether clients must present a certificate signed by the client CA.
    pub fn mutual(&self) -> bool {
        self.client_ca.is_some()
    }

    /// The tonic server configuration.
    pub fn config(&self) -> ServerTlsConfig {
        let config = ServerTlsConfig::new().identity(Identity::from_pem(&self.cert, &self.key.0));
        match &self.client_ca {
            Some(ca) => config.client_ca_root(Certificate::from_pem(ca)),
            None => config,
        }
    }
}

/// A client's TLS settings: the CA it trusts, optionally its own certificate (mutual TLS), and the name to
/// expect in the server's certificate when it differs from the URL's host.
#[derive(Debug, Clone, Default)]
pub struct ClientTls {
    ca: Option<Vec<u8>>,
    identity: Option<(Vec<u8>, KeyPem)>,
    domain: Option<String>,
}

impl ClientTls {
    /// Reads the PEM files; `cert` and `key` go together.
    pub fn from_files(
        ca: Option<&Path>,
        cert: Option<&Path>,
        key: Option<&Path>,
        domain: Option<String>,
    ) -> Result<ClientTls, TlsError> {
        let identity = match (cert, key) {
            (Some(c), Some(k)) => Some((read(c, "TLS certificate")?, KeyPem(read(k, "TLS key")?))),
            (None, None) => None,
            _ => return Err(TlsError::Invalid("--tls-cert and --tls-key go together".into())),
        };
        Ok(ClientTls { ca: ca.map(|p| read(p, "TLS CA")).transpose()?, identity, domain })
    }

    /// Whether any TLS setting was given.
    pub fn is_set(&self) -> bool {
        self.ca.is_some() || self.identity.is_some() || self.domain.is_some()
    }
}

/// Longest wait for the answer to one call (a watch stream's messages are covered by the keep-alive).
pub const CALL_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);
/// How often an idle connection is pinged.
pub const KEEP_ALIVE_INTERVAL: std::time::Duration = std::time::Duration::from_secs(10);
/// How long a ping may go unanswered before the connection is closed.
pub const KEEP_ALIVE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// An endpoint for `url`: plain for `http://`, TLS for `https://` (which needs a CA to trust, since this
/// build carries no system root store).
pub fn endpoint(url: &str, tls: &ClientTls) -> Result<Endpoint, TlsError> {
    // Every call has a deadline, and HTTP/2 pings find a coordinator that stopped answering (frozen, or
    // behind a partition) on an open stream too, so no client waits for ever.
    let endpoint = Endpoint::from_shared(url.to_owned())
        .map_err(|e| TlsError::Invalid(format!("invalid coordinator address {url:?}: {e}")))?
        .timeout(CALL_TIMEOUT)
        .http2_keep_alive_interval(KEEP_ALIVE_INTERVAL)
        .keep_alive_timeout(KEEP_ALIVE_TIMEOUT)
        .keep_alive_while_idle(true);
    if !url.starts_with("https://") {
        if tls.is_set() {
            return Err(TlsError::Invalid(format!("TLS options were given but {url} is not an https:// address")));
        }
        return Ok(endpoint);
    }
    let Some(ca) = &tls.ca else {
        return Err(TlsError::Invalid(format!(
            "{url} uses TLS: pass --tls-ca FILE with the CA that signed the coordinator's certificate"
        )));
    };
    let mut config = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca));
    if let Some((cert, key)) = &tls.identity {
        config = config.identity(Identity::from_pem(cert, &key.0));
    }
    if let Some(domain) = &tls.domain {
        config = config.domain_name(domain.clone());
    }
    endpoint.tls_config(config).map_err(|e| TlsError::Invalid(format!("TLS settings: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_and_tls_addresses_are_checked() {
        assert!(endpoint("http://127.0.0.1:1", &ClientTls::default()).is_ok());
        let err = endpoint("https://127.0.0.1:1", &ClientTls::default()).expect_err("needs a CA");
        assert!(err.to_string().contains("--tls-ca"));
        let with_domain = ClientTls { domain: Some("x".into()), ..ClientTls::default() };
        assert!(endpoint("http://127.0.0.1:1", &with_domain).is_err());
        assert!(endpoint("not a url", &ClientTls::default()).is_err());
    }

    #[test]
    fn keys_are_redacted() {
        let tls = ClientTls { identity: Some((b"cert".to_vec(), KeyPem(b"SECRET".to_vec()))), ..ClientTls::default() };
        assert!(!format!("{tls:?}").contains("SECRET"));
    }
}
