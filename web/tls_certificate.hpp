// The web port's TLS identity (docs/security.md "HTTPS"): the certificate and key a plant gives,
// or a self-signed pair the reader makes once beside its store; both checked before the listener
// serves with them, and an OpenSSL server context made of them (TLS 1.2 and later only).
//
// A self-signed pair is what a reader out of the box can have (no plant CA knows it yet): it
// encrypts, and its SHA-256 fingerprint, in the event log at start, lets an integrator tell it
// from a machine in the middle when the browser warns. A plant replaces it by pointing
// web.tls_certificate and web.tls_key at its own files; nothing here ever overwrites those.
// Thread-safety: pure functions of their arguments and the files named; reentrant.
#pragma once

#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "core/common/expected.hpp"

namespace boost::asio::ssl {
class context;
}

namespace fima::web {

// A PEM certificate (the server's first, then any intermediate CAs) and its PEM private key.
struct TlsFiles {
    std::string certificate;
    std::string key;
};

// Where the self-signed pair of the store at `store_path` is kept: <its folder>/tls/cert.pem and
// <its folder>/tls/key.pem.
[[nodiscard]] TlsFiles selfSignedFiles(const std::string& store_path);

// The names a self-signed certificate is made for: `names` that are DNS names (letters, digits,
// '-', '.') or IP addresses, then "localhost", 127.0.0.1 and ::1; duplicates dropped.
[[nodiscard]] std::vector<std::string> certificateNames(const std::vector<std::string>& names);

// Makes the self-signed pair at `files` unless both files exist already: an EC P-256 key (mode
// 0600, its folder 0700) and a certificate valid from `now` for 10 years, its CN the first of
// `names` (64 characters at most) and its subjectAltName every one (DNS: or IP:). Both are written
// to temporary files and renamed, so a crash leaves no half a pair. True when it made them, false
// when they were there. Errors: the folder or the files cannot be written; OpenSSL failed.
[[nodiscard]] Expected<bool> ensureSelfSignedPair(const TlsFiles& files, const std::vector<std::string>& names,
                                                  std::chrono::system_clock::time_point now);

// A certificate and key as read and checked.
struct TlsIdentity {
    std::string certificate_pem; // the whole file: the chain as given
    std::string key_pem;
    std::string subject;            // "CN=reader-07.plant.example, O=..." (RFC 2253)
    std::string fingerprint_sha256; // "AB:CD:...", as `openssl x509 -noout -fingerprint -sha256` prints it
    std::chrono::system_clock::time_point not_before, not_after;
    // Served all the same, but said in the event log: not valid yet, expired, expiring within
    // 30 days (browsers refuse the first two); a key file others may read.
    std::vector<std::string> warnings;
};

// Reads `files` (at most 1 MiB each) and checks them: a PEM certificate, an unencrypted PEM
// private key, the key the certificate's. Errors name the file and what is wrong with it.
[[nodiscard]] Expected<TlsIdentity> loadTlsIdentity(const TlsFiles& files, std::chrono::system_clock::time_point now);

// A server context for `identity`: TLS 1.2 and 1.3 only, no compression, no renegotiation,
// OpenSSL's default ciphers at security level 2 (so no RSA key under 2048 bits), the server's
// order of preference. Errors: OpenSSL refuses the chain or the key (its reason said).
[[nodiscard]] Expected<std::shared_ptr<boost::asio::ssl::context>> makeTlsContext(const TlsIdentity& identity);

} // namespace fima::web
