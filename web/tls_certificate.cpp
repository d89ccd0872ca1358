#include "web/tls_certificate.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <openssl/bio.h>
#include <openssl/bn.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/ssl.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <sstream>
#include <system_error>

#include <boost/asio/ssl/context.hpp>

namespace fima::web {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::system_clock;

constexpr std::uintmax_t kMaxFileBytes = std::uintmax_t{1024} * 1024;
constexpr int kValidDays = 3650;

struct Free {
    void operator()(BIO* p) const { BIO_free_all(p); }
    void operator()(EVP_PKEY* p) const { EVP_PKEY_free(p); }
    void operator()(X509* p) const { X509_free(p); }
    void operator()(X509_EXTENSION* p) const { X509_EXTENSION_free(p); }
    void operator()(BIGNUM* p) const { BN_free(p); }
};
template <typename T>
using Owned = std::unique_ptr<T, Free>;

// OpenSSL's reason for the last failure (its error queue emptied), or `fallback`.
std::string sslReason(const char* fallback) {
    std::string reason;
    while (const unsigned long e = ERR_get_error()) {
        if (reason.empty()) {
            const char* r = ERR_reason_error_string(e);
            reason = r != nullptr ? r : "";
        }
    }
    return reason.empty() ? fallback : reason;
}

bool isIpAddress(const std::string& s) {
    unsigned char buffer[16];
    return inet_pton(AF_INET, s.c_str(), buffer) == 1 || inet_pton(AF_INET6, s.c_str(), buffer) == 1;
}

bool isDnsName(const std::string& s) {
    return !s.empty() && s.size() <= 253 && s.front() != '.' && s.front() != '-' &&
           std::all_of(s.begin(), s.end(),
                       [](char c) { return std::isalnum(static_cast<unsigned char>(c)) != 0 || c == '-' || c == '.'; });
}

std::string pem(const std::function<int(BIO*)>& write) {
    Owned<BIO> bio(BIO_new(BIO_s_mem()));
    if (!bio || write(bio.get()) != 1) return {};
    BUF_MEM* mem = nullptr;
    BIO_get_mem_ptr(bio.get(), &mem);
    return mem == nullptr ? std::string() : std::string(mem->data, mem->length);
}

// `text` to `path` through a temporary file beside it, renamed over it once complete.
Status writeFileAtomically(const fs::path& path, const std::string& text, mode_t mode) {
    const fs::path tmp = path.string() + ".new";
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, mode);
    if (fd < 0) return ioError("cannot write " + tmp.string() + ": " + std::generic_category().message(errno));
    bool ok = ::fchmod(fd, mode) == 0; // O_CREAT's mode only applies to a new file
    std::size_t done = 0;
    while (ok && done < text.size()) {
        const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
        if (n <= 0) {
            ok = false;
            break;
        }
        done += static_cast<std::size_t>(n);
    }
    ok = ::fsync(fd) == 0 && ok;
    ok = ::close(fd) == 0 && ok;
    if (!ok || ::rename(tmp.c_str(), path.c_str()) != 0) {
        const std::string why = std::generic_category().message(errno);
        ::unlink(tmp.c_str());
        return ioError("cannot write " + path.string() + ": " + why);
    }
    return Done{};
}

Status addExtension(X509* cert, int nid, const std::string& value) {
    X509V3_CTX ctx;
    X509V3_set_ctx_nodb(&ctx);
    X509V3_set_ctx(&ctx, cert, cert, nullptr, nullptr, 0);
    Owned<X509_EXTENSION> ext(X509V3_EXT_conf_nid(nullptr, &ctx, nid, value.c_str()));
    if (!ext || X509_add_ext(cert, ext.get(), -1) != 1)
        return ioError("tls: cannot make the certificate's " + std::string(OBJ_nid2sn(nid)) + ": " +
                       sslReason("OpenSSL failed"));
    return Done{};
}

Expected<std::pair<std::string, std::string>> makeSelfSigned(const std::vector<std::string>& names,
                                                             Clock::time_point now) {
    Owned<EVP_PKEY> key(EVP_EC_gen("P-256"));
    Owned<X509> cert(X509_new());
    Owned<BIGNUM> serial(BN_new());
    if (!key || !cert || !serial) return ioError("tls: cannot make a key: " + sslReason("OpenSSL failed"));
    X509_set_version(cert.get(), 2); // v3, for its extensions
    // A random positive 127-bit serial (RFC 5280 4.1.2.2: unique per issuer, at most 20 octets).
    if (BN_rand(serial.get(), 127, BN_RAND_TOP_ANY, BN_RAND_BOTTOM_ANY) != 1 ||
        BN_to_ASN1_INTEGER(serial.get(), X509_get_serialNumber(cert.get())) == nullptr) {
        return ioError("tls: cannot make a serial number: " + sslReason("OpenSSL failed"));
    }
    std::time_t t = Clock::to_time_t(now);
    X509_time_adj_ex(X509_getm_notBefore(cert.get()), 0, 0, &t);
    X509_time_adj_ex(X509_getm_notAfter(cert.get()), kValidDays, 0, &t);
    X509_NAME* name = X509_get_subject_name(cert.get());
    const std::string cn = names.empty() || names.front().size() > 64 ? "fima-reader" : names.front();
    X509_NAME_add_entry_by_txt(name, "O", MBSTRING_ASC, reinterpret_cast<const unsigned char*>("FiMa-Reader"), -1, -1,
                               0);
    X509_NAME_add_entry_by_txt(name, "CN", MBSTRING_ASC, reinterpret_cast<const unsigned char*>(cn.c_str()), -1, -1, 0);
    X509_set_issuer_name(cert.get(), name);
    X509_set_pubkey(cert.get(), key.get());
    std::string san;
    for (const auto& n : names)
        san += (san.empty() ? "" : ",") + std::string(isIpAddress(n) ? "IP:" : "DNS:") + n;
    for (const auto& [nid, value] :
         std::vector<std::pair<int, std::string>>{{NID_basic_constraints, "critical,CA:FALSE"},
                                                  {NID_key_usage, "critical,digitalSignature"},
                                                  {NID_ext_key_usage, "serverAuth"},
                                                  {NID_subject_key_identifier, "hash"},
                                                  {NID_subject_alt_name, san}}) {
        if (auto s = addExtension(cert.get(), nid, value); !s) return s.error();
    }
    if (X509_sign(cert.get(), key.get(), EVP_sha256()) == 0)
        return ioError("tls: cannot sign the certificate: " + sslReason("OpenSSL failed"));
    std::string cert_pem = pem([&](BIO* b) { return PEM_write_bio_X509(b, cert.get()); });
    std::string key_pem =
        pem([&](BIO* b) { return PEM_write_bio_PrivateKey(b, key.get(), nullptr, nullptr, 0, nullptr, nullptr); });
    if (cert_pem.empty() || key_pem.empty())
        return ioError("tls: cannot encode the pair: " + sslReason("OpenSSL failed"));
    return std::make_pair(std::move(cert_pem), std::move(key_pem));
}

// The file's text, or why not: missing, unreadable, larger than a certificate chain could be.
Expected<std::string> readSmallFile(const std::string& path, const char* what) {
    std::error_code ec;
    const auto size = fs::file_size(path, ec);
    if (ec) return ioError("tls: the " + std::string(what) + " " + path + " cannot be read: " + ec.message());
    if (size > kMaxFileBytes)
        return invalidArgument("tls: the " + std::string(what) + " " + path + " is larger than 1 MiB: not a PEM file");
    std::ifstream in(path, std::ios::binary);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (!in.good() && !in.eof())
        return ioError("tls: the " + std::string(what) + " " + path +
                       " cannot be read: " + std::generic_category().message(errno));
    return text;
}

Clock::time_point toTimePoint(const ASN1_TIME* t) {
    std::tm tm{};
    if (ASN1_TIME_to_tm(t, &tm) != 1) return {};
    return Clock::from_time_t(timegm(&tm));
}

std::string dateText(Clock::time_point t) {
    const std::time_t tt = Clock::to_time_t(t);
    std::tm tm{};
    gmtime_r(&tt, &tm);
    char buffer[32];
    std::strftime(buffer, sizeof buffer, "%Y-%m-%d %H:%M UTC", &tm);
    return buffer;
}

std::string fingerprint(X509* cert) {
    unsigned char md[EVP_MAX_MD_SIZE];
    unsigned int n = 0;
    if (X509_digest(cert, EVP_sha256(), md, &n) != 1) return {};
    static constexpr char kHex[] = "0123456789ABCDEF";
    std::string out;
    for (unsigned int i = 0; i < n; ++i) {
        if (i > 0) out += ':';
        out += kHex[md[i] >> 4];
        out += kHex[md[i] & 15];
    }
    return out;
}

std::string subjectOf(X509* cert) {
    return pem(
        [&](BIO* b) { return X509_NAME_print_ex(b, X509_get_subject_name(cert), 0, XN_FLAG_RFC2253) >= 0 ? 1 : 0; });
}

// No passphrase: an encrypted key is refused rather than prompted for (no one types at a reader).
int noPassphrase(char*, int, int, void*) { return -1; }

} // namespace

TlsFiles selfSignedFiles(const std::string& store_path) {
    std::error_code ec;
    fs::path dir = fs::absolute(store_path, ec).parent_path();
    if (ec) dir = fs::path(store_path).parent_path();
    return {(dir / "tls" / "cert.pem").string(), (dir / "tls" / "key.pem").string()};
}

std::vector<std::string> certificateNames(const std::vector<std::string>& names) {
    std::vector<std::string> out;
    const auto add = [&](const std::string& n) {
        if (!(isIpAddress(n) || isDnsName(n))) return;
        const bool seen = std::any_of(out.begin(), out.end(), [&](const std::string& o) {
            return o.size() == n.size() && std::equal(o.begin(), o.end(), n.begin(), [](char a, char b) {
                       return std::tolower(static_cast<unsigned char>(a)) ==
                              std::tolower(static_cast<unsigned char>(b));
                   });
        });
        if (!seen) out.push_back(n);
    };
    for (const auto& n : names)
        add(n);
    for (const char* n : {"localhost", "127.0.0.1", "::1"})
        add(n);
    return out;
}

Expected<bool> ensureSelfSignedPair(const TlsFiles& files, const std::vector<std::string>& names,
                                    Clock::time_point now) {
    std::error_code ec;
    if (fs::exists(files.certificate, ec) && fs::exists(files.key, ec)) return false;
    const fs::path dir = fs::path(files.key).parent_path();
    if (!dir.empty()) {
        fs::create_directories(dir, ec);
        if (ec) return ioError("tls: cannot make the folder " + dir.string() + ": " + ec.message());
        ::chmod(dir.c_str(), 0700);
    }
    auto pair = makeSelfSigned(names, now);
    if (!pair) return pair.error();
    // The key first: a certificate never exists without its key, so "both exist" means a pair.
    if (auto s = writeFileAtomically(files.key, pair->second, 0600); !s) return s.error();
    if (auto s = writeFileAtomically(files.certificate, pair->first, 0644); !s) return s.error();
    return true;
}

Expected<TlsIdentity> loadTlsIdentity(const TlsFiles& files, Clock::time_point now) {
    TlsIdentity id;
    auto cert_text = readSmallFile(files.certificate, "certificate");
    if (!cert_text) return cert_text.error();
    auto key_text = readSmallFile(files.key, "key");
    if (!key_text) return key_text.error();
    ERR_clear_error();
    Owned<BIO> cert_bio(BIO_new_mem_buf(cert_text->data(), static_cast<int>(cert_text->size())));
    Owned<X509> cert(PEM_read_bio_X509(cert_bio.get(), nullptr, noPassphrase, nullptr));
    if (!cert) {
        return invalidArgument("tls: the certificate " + files.certificate +
                               " is not a PEM certificate (-----BEGIN CERTIFICATE-----): " + sslReason("unreadable"));
    }
    Owned<BIO> key_bio(BIO_new_mem_buf(key_text->data(), static_cast<int>(key_text->size())));
    Owned<EVP_PKEY> key(PEM_read_bio_PrivateKey(key_bio.get(), nullptr, noPassphrase, nullptr));
    if (!key) {
        return invalidArgument("tls: the key " + files.key +
                               " is not an unencrypted PEM private key (a key with a passphrase is not taken): " +
                               sslReason("unreadable"));
    }
    if (X509_check_private_key(cert.get(), key.get()) != 1) {
        ERR_clear_error();
        return invalidArgument("tls: the key " + files.key + " does not belong to the certificate " +
                               files.certificate + " (web.tls_key must be the certificate's own private key)");
    }
    id.certificate_pem = std::move(*cert_text);
    id.key_pem = std::move(*key_text);
    id.subject = subjectOf(cert.get());
    id.fingerprint_sha256 = fingerprint(cert.get());
    id.not_before = toTimePoint(X509_get0_notBefore(cert.get()));
    id.not_after = toTimePoint(X509_get0_notAfter(cert.get()));
    const std::string which = "the certificate " + files.certificate;
    if (now < id.not_before) {
        id.warnings.push_back(which + " is not valid before " + dateText(id.not_before) +
                              ": browsers refuse it until then (is the reader's clock right?)");
    } else if (now >= id.not_after) {
        id.warnings.push_back(which + " expired on " + dateText(id.not_after) +
                              ": browsers refuse it; give the reader a new one");
    } else if (id.not_after - now < std::chrono::hours(24 * 30)) {
        id.warnings.push_back(which + " expires on " + dateText(id.not_after) + ": give the reader a new one soon");
    }
    // Whoever reads the key can pose as the reader: it is the service's alone.
    struct stat st {};
    if (::stat(files.key.c_str(), &st) == 0 && (st.st_mode & 077) != 0) {
        char mode[8];
        std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777));
        id.warnings.push_back("the key " + files.key + " can be read by other users (mode " + mode +
                              "): make it the service user's alone (chmod 600)");
    }
    return id;
}

Expected<std::shared_ptr<boost::asio::ssl::context>> makeTlsContext(const TlsIdentity& identity) {
    namespace ssl = boost::asio::ssl;
    auto ctx = std::make_shared<ssl::context>(ssl::context::tls_server);
    boost::system::error_code ec;
    ctx->set_options(ssl::context::default_workarounds | ssl::context::no_sslv2 | ssl::context::no_sslv3 |
                         ssl::context::no_tlsv1 | ssl::context::no_tlsv1_1 | ssl::context::no_compression |
                         ssl::context::single_dh_use,
                     ec);
    SSL_CTX* native = ctx->native_handle();
    SSL_CTX_set_options(native, SSL_OP_CIPHER_SERVER_PREFERENCE | SSL_OP_NO_RENEGOTIATION);
    if (ec || SSL_CTX_set_min_proto_version(native, TLS1_2_VERSION) != 1)
        return ioError("tls: cannot set the protocol versions: " + sslReason("OpenSSL failed"));
    SSL_CTX_set_security_level(native, 2);
    ERR_clear_error();
    ctx->use_certificate_chain(boost::asio::buffer(identity.certificate_pem), ec);
    if (ec) return invalidArgument("tls: the certificate chain is refused: " + sslReason(ec.message().c_str()));
    ctx->use_private_key(boost::asio::buffer(identity.key_pem), ssl::context::pem, ec);
    if (ec) return invalidArgument("tls: the key is refused: " + sslReason(ec.message().c_str()));
    if (SSL_CTX_check_private_key(native) != 1)
        return invalidArgument("tls: the key does not belong to the certificate: " + sslReason("mismatch"));
    return ctx;
}

} // namespace fima::web
