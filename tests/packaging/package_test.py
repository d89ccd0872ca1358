#!/usr/bin/python3
"""Tests of the Debian packages: fima-reader, libfima-client2, libfima-client-dev and
python3-fima-client (packaging/, cmake/FimaPackaging.cmake, cmake/FimaClientInstall.cmake,
docs/deploy.md, docs/protocol.md §8).

Build   runs cpack in the build tree (the ctest fixture the others need): the four packages.
Contents lists each package with dpkg-deb: every file, its mode and owner, the control files and
        conffiles, the unit's fields, the udev rule, the default options, the man page; the client
        packages' fields, links, shlibs and the library's exported symbols.
Lintian runs lintian on the four: no error, and no warning beyond the ones listed in
        LINTIAN_ALLOWED with their reasons.
Unit    runs systemd-analyze verify on the unit as installed, and its security rating.
Install installs into a throwaway root with a fresh dpkg database (dpkg --root, maintainer
        scripts run chrootless with DPKG_ROOT, as Debian supports): the user, the enabled unit,
        `fima --version` from it (with the build machine's libraries: the root has no others); an upgrade from a previous build keeps the store and a local
        change to the conffile; removal keeps the store; purge deletes it, the user and the group.
Clients installs the three client packages into a throwaway root as Install does, builds the
        example dock_client (client/examples, shown verbatim in docs/protocol.md §8) against the
        installed files with CMake's find_package(FimaClient) and with pkg-config, and runs it and the
        Python example with the installed module against `fima serve` on the simulated camera.

Usage: package_test.py --build-dir DIR --version V [unittest arguments, e.g. a class name]
Every tool it needs is in packaging/install-deps.sh: a missing one fails the test, it never skips.
"""

import argparse
import gzip
import os
import re
import shutil
import subprocess
import sys
import tempfile
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "soak"))
import soakload  # noqa: E402  (the server on free ports)

SOURCE = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
BUILD = None
VERSION = None
ARCH = None
TOOLS = ("cpack", "dpkg", "dpkg-deb", "lintian", "systemd-analyze", "groff", "man", "systemd-sysusers",
         "deb-systemd-helper", "userdel", "groupdel", "sqlite3", "cmake", "pkg-config", "c++", "readelf",
         "dpkg-architecture")
# The packages cpack writes: name -> architecture ("all" or the machine's: None).
PACKAGES = {"fima-reader": None, "libfima-client2": None, "libfima-client-dev": None, "python3-fima-client": "all"}

# lintian warnings (and infos) the packages have on purpose: tag -> the packages, and why (above each).
# Anything else fails.
LINTIAN_ALLOWED = {
    # I: the service is systemd's only: Type=notify, the watchdog and the sandbox (docs/deploy.md
    # §2) have no sysvinit equivalent, so there is no init.d script to ship.
    "package-supports-alternative-init-but-no-init.d-script": ("fima-reader",),
    # I: the build's compile flags are the project's (cmake/FimaCompileOptions.cmake), not
    # dpkg-buildflags': -D_FORTIFY_SOURCE=2 would recompile every target with -Werror and clash
    # with the sanitizer builds; left for a change of the compile options of its own.
    "hardening-no-fortify-functions": ("fima-reader", "libfima-client2"),
    # W: libfima-client2's postinst and postrm do nothing: the ldconfig trigger refreshes the
    # library cache, as Debian wants, but CPack 3.25 writes scripts calling ldconfig itself
    # (maintscript-calls-ldconfig, and a failure in an installation into another root) for any
    # package with a library under /usr/lib unless the package brings its own.
    "maintainer-script-empty": ("libfima-client2",),
    # I: no symbols file, the shlibs file instead (libfima-client2 (>= version)): a C++ library's
    # symbols file lists mangled names that change with the compiler; the ABI is the SONAME, bumped
    # with any change of a public struct (client/CMakeLists.txt).
    "no-symbols-control-file": ("libfima-client2",),
}


def run(*cmd, check=True, **kw):
    out = subprocess.run(list(cmd), capture_output=True, text=True, **kw)
    if check and out.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} exited with {out.returncode}:\n{out.stdout}{out.stderr}")
    return out


def deb_path(package="fima-reader"):
    return os.path.join(BUILD, "packages", f"{package}_{VERSION}_{PACKAGES[package] or ARCH}.deb")


def require_deb(test, package="fima-reader"):
    if not os.path.isfile(deb_path(package)):
        test.fail(f"no package {deb_path(package)}: the Build test (ctest fixture) did not make it")
    return deb_path(package)


def listing(deb):
    """dpkg-deb -c: {path: mode, or "-> target" for a link}; every entry root/root, every directory 0755."""
    files = {}
    for line in run("dpkg-deb", "-c", deb).stdout.splitlines():
        mode, owner, _size, _date, _time, path, *rest = line.split()
        assert owner == "root/root", line
        path = path[1:].rstrip("/") or "/"
        if mode.startswith("d"):
            assert mode == "drwxr-xr-x", line
        elif mode.startswith("l"):
            assert rest[0] == "->" and mode == "lrwxrwxrwx", line
            files[path] = f"-> {rest[1]}"
        else:
            assert rest == [], line
            files[path] = mode
    return files


def control_members(deb):
    """The control archive's files and their modes."""
    tar = subprocess.run(["dpkg-deb", "--ctrl-tarfile", deb], capture_output=True, check=True).stdout
    out = subprocess.run(["tar", "-tvf", "-"], input=tar, capture_output=True, check=True).stdout.decode()
    return {line.split()[-1].lstrip("./"): line.split()[0] for line in out.splitlines() if not line.startswith("d")}


def package_file(deb, path):
    """The bytes of one file of the package's data."""
    tar = subprocess.run(["dpkg-deb", "--fsys-tarfile", deb], capture_output=True, check=True).stdout
    out = subprocess.run(["tar", "-xO", "." + path], input=tar, capture_output=True)
    if out.returncode != 0:
        raise AssertionError(f"{path} is not in {deb}: {out.stderr.decode()}")
    return out.stdout


def unit_fields(text):
    """systemd unit file -> {(section, key): [values]} (repeated keys keep every value)."""
    fields, section = {}, None
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        fields.setdefault((section, key), []).append(value)
    return fields


class Build(unittest.TestCase):
    def test_cpack_writes_the_packages(self):
        for package in PACKAGES:
            if os.path.exists(deb_path(package)):
                os.remove(deb_path(package))
        run("cpack", "--config", os.path.join(BUILD, "CPackConfig.cmake"), cwd=BUILD)
        for package in PACKAGES:
            self.assertTrue(os.path.isfile(deb_path(package)), os.listdir(os.path.join(BUILD, "packages")))


class Contents(unittest.TestCase):
    # Every file of the package, with its mode; directories are 0755. Nothing else may be in it.
    EXPECTED = {
        "/usr/bin/fima": "-rwxr-xr-x",
        "/usr/share/man/man1/fima.1.gz": "-rw-r--r--",
        "/lib/systemd/system/fima-reader.service": "-rw-r--r--",
        "/lib/udev/rules.d/60-fima-reader.rules": "-rw-r--r--",
        "/usr/lib/sysusers.d/fima-reader.conf": "-rw-r--r--",
        "/etc/default/fima-reader": "-rw-r--r--",
        "/usr/share/doc/fima-reader/copyright": "-rw-r--r--",
        "/usr/share/doc/fima-reader/changelog.gz": "-rw-r--r--",
        **{f"/usr/share/doc/fima-reader/{d}.md": "-rw-r--r--"
           for d in ("deploy", "modbus", "protocol", "server", "store", "http-api", "camera-and-light",
                     "calibration")},
    }

    @classmethod
    def setUpClass(cls):
        cls.deb = deb_path()

    def setUp(self):
        require_deb(self)

    def test_files_modes_and_owners(self):
        self.assertEqual(listing(self.deb), self.EXPECTED)

    def test_control_fields(self):
        f = lambda name: run("dpkg-deb", "-f", self.deb, name).stdout.strip()  # noqa: E731
        self.assertEqual(f("Package"), "fima-reader")
        self.assertEqual(f("Version"), VERSION)
        self.assertEqual(f("Architecture"), ARCH)
        depends = [d.strip() for d in f("Depends").split(",")]
        for needed in ("systemd", "passwd", "libsqlite3-0", "libmodbus5", "libsystemd0"):
            self.assertTrue(any(d.split(" ")[0] == needed for d in depends), f"{needed} not in {depends}")
        self.assertTrue(any(d.startswith("libopencv-core") for d in depends), depends)
        self.assertRegex(f("Maintainer"), r"^[^<>]+ <[^@<>]+@[^@<>]+>$")
        description = f("Description")
        self.assertIn("\n", description, "an extended description")

    def test_control_members_and_conffiles(self):
        self.assertEqual(control_members(self.deb), {"control": "-rw-r--r--", "md5sums": "-rw-r--r--", "conffiles": "-rw-r--r--",
                                 "postinst": "-rwxr-xr-x", "prerm": "-rwxr-xr-x", "postrm": "-rwxr-xr-x"})
        conffiles = run("dpkg-deb", "-I", self.deb, "conffiles").stdout.split()
        self.assertEqual(conffiles, ["/etc/default/fima-reader"])
        for script in ("postinst", "prerm", "postrm"):
            text = run("dpkg-deb", "-I", self.deb, script).stdout
            self.assertTrue(text.startswith("#!/bin/sh\n"), script)
            self.assertIn("\nset -e\n", text, script)
            with tempfile.NamedTemporaryFile("w", suffix=script) as f:
                f.write(text)
                f.flush()
                run("sh", "-n", f.name)

    def test_the_unit(self):
        u = unit_fields(package_file(self.deb, "/lib/systemd/system/fima-reader.service").decode())
        s = lambda key: u.get(("Service", key), [])  # noqa: E731
        self.assertEqual(s("Type"), ["notify"])
        self.assertEqual(s("User"), ["fima-reader"])
        self.assertEqual(s("StateDirectory"), ["fima-reader"])
        self.assertEqual(s("Restart"), ["always"])
        # No start limit: systemd never gives up restarting it for good (docs/deploy.md §2.1).
        self.assertEqual(u.get(("Unit", "StartLimitIntervalSec")), ["0"])
        self.assertEqual(len(s("WatchdogSec")), 1)
        self.assertRegex(s("WatchdogSec")[0], r"^[0-9]+s$")
        self.assertEqual(s("ExecStart"), ["/usr/bin/fima serve --db /var/lib/fima-reader/fima.db $FIMA_SERVE_OPTIONS"])
        self.assertEqual(s("EnvironmentFile"), ["-/etc/default/fima-reader"])
        for key, value in (("ProtectSystem", "strict"), ("ProtectHome", "yes"), ("PrivateTmp", "yes"),
                           ("NoNewPrivileges", "yes"), ("CapabilityBoundingSet", "CAP_NET_BIND_SERVICE"),
                           ("AmbientCapabilities", "CAP_NET_BIND_SERVICE"), ("DevicePolicy", "closed")):
            self.assertEqual(s(key), [value], key)
        self.assertEqual(sorted(s("DeviceAllow")), ["char-gpiochip rw", "char-video4linux rw"])
        self.assertEqual(s("SupplementaryGroups"), ["video"])
        self.assertNotIn(("Service", "DynamicUser"), u)
        self.assertNotIn(("Service", "PrivateDevices"), u, "it would hide the camera")
        self.assertEqual(u.get(("Install", "WantedBy")), ["multi-user.target"])

    def test_the_default_options(self):
        text = package_file(self.deb, "/etc/default/fima-reader").decode()
        assignments = [line for line in text.splitlines() if line and not line.startswith("#")]
        self.assertEqual(assignments, ['FIMA_SERVE_OPTIONS="--modbus-port 502"'])  # 127.0.0.1 until opened
        # Every option named there is one `fima serve` takes.
        serve_help = run(os.path.join(BUILD, "app", "fima"), "serve", "--help").stdout
        for option in set(re.findall(r"--[a-z][a-z-]+", text)):
            self.assertIn(option, serve_help, option)

    def test_the_udev_rule(self):
        text = package_file(self.deb, "/lib/udev/rules.d/60-fima-reader.rules").decode()
        rules = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
        self.assertEqual(len(rules), 2, rules)
        pair = re.compile(r'^\s*([A-Z_]+)(==|=|\+=)"([^"]*)"\s*$')
        parsed = []
        for rule in rules:
            pairs = [pair.match(p) for p in rule.split(",")]
            self.assertTrue(all(pairs), rule)
            parsed.append({(m.group(1), m.group(2)): m.group(3) for m in pairs})
        video, gpio = parsed
        self.assertEqual(video[("SUBSYSTEM", "==")], "video4linux")
        self.assertEqual(video[("GROUP", "=")], "video")
        self.assertEqual(gpio[("SUBSYSTEM", "==")], "gpio")
        self.assertEqual(gpio[("KERNEL", "==")], "gpiochip[0-9]*")
        self.assertEqual(gpio[("GROUP", "=")], "fima-reader")
        for r in parsed:
            self.assertEqual(r[("MODE", "=")], "0660")

    def test_the_man_page(self):
        page = gzip.decompress(package_file(self.deb, "/usr/share/man/man1/fima.1.gz")).decode()
        title = page.splitlines()[1]
        self.assertRegex(title, rf'^\.TH FIMA "1" "[A-Z][a-z]+ [0-9]{{4}}" "fima {re.escape(VERSION)}" ')
        # One section per subcommand, made from its own --help.
        top_help = run(os.path.join(BUILD, "app", "fima"), "--help").stdout
        commands = re.findall(r"^  ([a-z]+)\s", top_help.split("Subcommands:")[-1], re.M)
        self.assertGreaterEqual(len(commands), 10, top_help)
        sections = re.findall(r'^\.SS "fima ([a-z]+)"$', page, re.M)
        self.assertEqual(sections, commands)
        with tempfile.NamedTemporaryFile("w", suffix=".1") as f:
            f.write(page)
            f.flush()
            out = run("groff", "-man", "-ww", "-z", "-Tutf8", f.name)
            self.assertEqual(out.stderr, "", "groff warnings")
            text = run("man", "-l", "--no-hyphenation", f.name, env=dict(os.environ, MANWIDTH="100")).stdout
        self.assertIn("fima serve", text)
        self.assertIn("--modbus-port", text)
        self.assertIn("/var/lib/fima-reader/fima.db", text)


class ClientContents(unittest.TestCase):
    """libfima-client2, libfima-client-dev, python3-fima-client: files, fields, links, the library."""

    def setUp(self):
        self.multiarch = run("dpkg-architecture", "-qDEB_HOST_MULTIARCH").stdout.strip()
        self.libdir = f"/usr/lib/{self.multiarch}"

    @staticmethod
    def docs(package, *extra):
        return {f"/usr/share/doc/{package}/{name}": "-rw-r--r--" for name in ("copyright", "changelog.gz", *extra)}

    def field(self, deb, name):
        return run("dpkg-deb", "-f", deb, name).stdout.strip()

    def test_the_library_package(self):
        deb = require_deb(self, "libfima-client2")
        self.assertEqual(listing(deb), {
            f"{self.libdir}/libfima-client.so.2.0.0": "-rw-r--r--",
            f"{self.libdir}/libfima-client.so.2": "-> libfima-client.so.2.0.0",
            **self.docs("libfima-client2")})
        self.assertEqual(self.field(deb, "Section"), "libs")
        self.assertEqual(self.field(deb, "Source"), "fima-reader")
        depends = [d.split(" ")[0] for d in self.field(deb, "Depends").split(", ")]
        self.assertEqual(sorted(depends), ["libc6", "libgcc-s1", "libstdc++6", "zlib1g"])
        self.assertEqual(control_members(deb), {"control": "-rw-r--r--", "md5sums": "-rw-r--r--",
                                                "shlibs": "-rw-r--r--", "triggers": "-rw-r--r--",
                                                "postinst": "-rwxr-xr-x", "postrm": "-rwxr-xr-x"})
        self.assertEqual(run("dpkg-deb", "-I", deb, "shlibs").stdout.strip(),
                         f"libfima-client 2 libfima-client2 (>= {VERSION})")
        self.assertEqual(run("dpkg-deb", "-I", deb, "triggers").stdout.strip(), "activate-noawait ldconfig")

    def test_the_library_exports_its_api_only(self):
        tree = tempfile.mkdtemp(prefix="fima-lib-")
        self.addCleanup(shutil.rmtree, tree)
        run("dpkg-deb", "-x", require_deb(self, "libfima-client2"), tree)
        lib = os.path.join(tree, self.libdir.lstrip("/"), "libfima-client.so.2.0.0")
        dynamic = run("readelf", "-d", lib).stdout
        self.assertIn("Library soname: [libfima-client.so.2]", dynamic)
        self.assertNotIn("RPATH", dynamic)
        self.assertNotIn("RUNPATH", dynamic)
        self.assertIn("BIND_NOW", dynamic)
        symbols = run("nm", "-D", "-C", "--defined-only", lib).stdout.splitlines()
        names = [line.split(" ", 2)[2].split("@@")[0] for line in symbols if len(line.split(" ", 2)) == 3]
        self.assertIn("fima::protocol::stream::StreamClient::receive()", names)
        foreign = [n for n in names if not n.startswith(("fima::", "typeinfo for fima::", "typeinfo name for fima::",
                                                         "vtable for fima::", "FIMA_CLIENT_2"))]
        self.assertEqual(foreign, [], "only the fima:: API is exported (client/fima_client.map)")

    def test_the_development_package(self):
        deb = require_deb(self, "libfima-client-dev")
        cmake = f"{self.libdir}/cmake/FimaClient"
        headers = ("client/stream_client.hpp", "protocol/stream_messages.hpp", "protocol/stream_frame.hpp",
                   "protocol/reader_result.hpp", "core/common/expected.hpp")
        files = listing(deb)
        targets = [p for p in files if re.fullmatch(re.escape(cmake) + r"/FimaClientTargets-[a-z]+\.cmake", p)]
        self.assertEqual(len(targets), 1, files)
        self.assertEqual(files, {
            **{f"/usr/include/fima/{h}": "-rw-r--r--" for h in headers},
            f"{self.libdir}/libfima-client.so": "-> libfima-client.so.2",
            f"{self.libdir}/pkgconfig/fima-client.pc": "-rw-r--r--",
            **{f"{cmake}/{name}": "-rw-r--r--" for name in ("FimaClientConfig.cmake", "FimaClientConfigVersion.cmake",
                                                           "FimaClientTargets.cmake")},
            targets[0]: "-rw-r--r--",
            **self.docs("libfima-client-dev", "protocol.md")})
        self.assertEqual(self.field(deb, "Section"), "libdevel")
        self.assertEqual(self.field(deb, "Depends"), f"libfima-client2 (= {VERSION})")
        # Every header the installed ones include is installed too (or the standard library's).
        for h in headers:
            text = package_file(deb, f"/usr/include/fima/{h}").decode()
            for included in re.findall(r'^#include "([^"]+)"', text, re.M):
                self.assertIn(f"/usr/include/fima/{included}", files, f"{h} includes {included}")

    def test_the_python_package(self):
        deb = require_deb(self, "python3-fima-client")
        self.assertEqual(listing(deb), {
            "/usr/lib/python3/dist-packages/fima_client/__init__.py": "-rw-r--r--",
            **self.docs("python3-fima-client", "protocol.md")})
        self.assertEqual(self.field(deb, "Architecture"), "all")
        self.assertEqual(self.field(deb, "Section"), "python")
        self.assertEqual(self.field(deb, "Depends"), "python3:any (>= 3.9)")
        self.assertEqual(control_members(deb), {"control": "-rw-r--r--", "md5sums": "-rw-r--r--",
                                                "postinst": "-rwxr-xr-x", "prerm": "-rwxr-xr-x"})
        # The module is the source tree's, byte for byte: one implementation.
        with open(os.path.join(SOURCE, "client/python/fima_client/__init__.py"), "rb") as f:
            self.assertEqual(package_file(deb, "/usr/lib/python3/dist-packages/fima_client/__init__.py"), f.read())


class Lintian(unittest.TestCase):
    def test_no_errors_and_only_explained_warnings(self):
        debs = [require_deb(self, package) for package in PACKAGES]
        out = run("lintian", "--display-info", "--no-cfg", "--tag-display-limit", "0", *debs, check=False)
        tags = [line for line in out.stdout.splitlines() if re.match(r"^[EWIXP]: ", line)]
        errors = [t for t in tags if t.startswith("E: ")]
        self.assertEqual(errors, [], out.stdout)
        self.assertIn(out.returncode, (0, 2), out.stdout + out.stderr)  # 2: tags found at all
        unexplained = [t for t in tags if t.split()[1].rstrip(":") not in LINTIAN_ALLOWED.get(t.split()[2], ())]
        self.assertEqual(unexplained, [], "lintian tags without a reason in LINTIAN_ALLOWED")


class Unit(unittest.TestCase):
    def setUp(self):
        self.root = tempfile.mkdtemp(prefix="fima-unit-")
        self.addCleanup(shutil.rmtree, self.root)
        deb = require_deb(self)
        run("dpkg-deb", "-x", deb, self.root)
        # The units it refers to (sysinit.target, network.target, ...) from the host's systemd.
        units = os.path.join(self.root, "lib/systemd/system")
        self.assertTrue(os.path.isfile("/lib/systemd/system/sysinit.target"), "systemd is not installed")
        for name in os.listdir("/lib/systemd/system"):
            if not os.path.lexists(os.path.join(units, name)):
                src = os.path.join("/lib/systemd/system", name)
                if os.path.islink(src):
                    os.symlink(os.readlink(src), os.path.join(units, name))
                elif os.path.isfile(src):
                    shutil.copy(src, units)
        self.unit = os.path.join(units, "fima-reader.service")

    def test_systemd_analyze_verify(self):
        out = run("systemd-analyze", "verify", f"--root={self.root}", "--man=no", self.unit, check=False)
        self.assertEqual(out.returncode, 0, out.stdout + out.stderr)
        self.assertEqual(out.stderr.strip(), "", "systemd-analyze verify says something")

    def test_systemd_analyze_verify_fails_on_a_broken_unit(self):
        # The check above can fail: a typo in a directive is reported.
        with open(self.unit, "a") as f:
            f.write("ProtectSystm=strict\n")
        out = run("systemd-analyze", "verify", f"--root={self.root}", "--man=no", self.unit, check=False)
        self.assertIn("ProtectSystm", out.stderr)

    def test_security_exposure(self):
        out = run("systemd-analyze", "security", "--offline=yes", f"--root={self.root}", "--no-pager",
                  self.unit, check=False)
        m = re.search(r"Overall exposure level for fima-reader\.service: ([0-9.]+)", out.stdout)
        self.assertTrue(m, out.stdout + out.stderr)
        print(f"\nsystemd-analyze security: exposure {m.group(1)}", file=sys.stderr)
        self.assertLessEqual(float(m.group(1)), 2.5, out.stdout)


class Install(unittest.TestCase):
    """dpkg into a throwaway root; maintainer scripts run chrootless with DPKG_ROOT set."""

    def setUp(self):
        self.deb = require_deb(self)
        self.root = tempfile.mkdtemp(prefix="fima-root-")
        self.addCleanup(shutil.rmtree, self.root)
        for d in ("var/lib/dpkg/info", "var/lib/dpkg/updates", "etc", "usr/sbin"):
            os.makedirs(os.path.join(self.root, d))
        open(os.path.join(self.root, "var/lib/dpkg/status"), "w").close()
        # A base system's groups (base-passwd): video exists before the package comes.
        with open(os.path.join(self.root, "etc/group"), "w") as f:
            f.write("root:x:0:\nvideo:x:44:\n")
        with open(os.path.join(self.root, "etc/passwd"), "w") as f:
            f.write("root:x:0:0:root:/root:/bin/sh\n")
        self.store = os.path.join(self.root, "var/lib/fima-reader/fima.db")

    def dpkg(self, *args):
        return run("dpkg", f"--root={self.root}", "--force-script-chrootless", "--force-depends",
                   "--force-not-root", "--log=/dev/null", *args)

    def fima(self, *args):
        return run(os.path.join(self.root, "usr/bin/fima"), *args)

    def state(self):
        return run("dpkg-query", f"--admindir={self.root}/var/lib/dpkg", "-W", "-f=${Status} ${Version}",
                   "fima-reader", check=False).stdout

    def passwd(self, name="passwd"):
        with open(os.path.join(self.root, "etc", name)) as f:
            return f.read()

    def previous_build(self):
        """This package as an older version (`VERSION~prev`), for the upgrade."""
        tree = os.path.join(self.root + "-old")
        self.addCleanup(shutil.rmtree, tree, True)
        run("dpkg-deb", "-R", self.deb, tree)
        control = os.path.join(tree, "DEBIAN/control")
        with open(control) as f:
            text = f.read()
        with open(control, "w") as f:
            f.write(re.sub(r"^Version: .*$", f"Version: {VERSION}~prev", text, flags=re.M))
        old = self.root + "-old.deb"
        self.addCleanup(os.remove, old)
        run("dpkg-deb", "--root-owner-group", "-b", tree, old)
        return old

    def make_store(self):
        """What the service's first start leaves: the store in its state directory (systemd makes
        the directory for StateDirectory=; fima makes the store with its defaults)."""
        os.makedirs(os.path.dirname(self.store), exist_ok=True)
        self.fima("config", "set", "camera.fps", "30", "--db", self.store)

    def test_install_upgrade_remove_purge(self):
        # Install a previous build.
        self.dpkg("-i", self.previous_build())
        self.assertEqual(self.state(), f"install ok installed {VERSION}~prev")
        self.assertEqual(self.fima("--version").stdout.strip(), f"fima {VERSION}")
        self.assertRegex(self.passwd(), r"(?m)^fima-reader:x:[0-9]+:[0-9]+:FiMa-Reader service:/var/lib/fima-reader:"
                                        r"/usr/sbin/nologin$")
        self.assertRegex(self.passwd("group"), r"(?m)^video:x:44:fima-reader$")
        self.assertRegex(self.passwd("group"), r"(?m)^fima-reader:x:[0-9]+:$")
        wants = os.path.join(self.root, "etc/systemd/system/multi-user.target.wants/fima-reader.service")
        self.assertEqual(os.readlink(wants), "/lib/systemd/system/fima-reader.service", "enabled")

        # The service's first start, and a local change to the options.
        self.make_store()
        default = os.path.join(self.root, "etc/default/fima-reader")
        with open(default, "a") as f:
            f.write('FIMA_SERVE_OPTIONS="$FIMA_SERVE_OPTIONS --camera /dev/video0"\n')

        # Upgrade: the store and the local change stay; the new program opens (and would migrate) it.
        self.dpkg("-i", self.deb)
        self.assertEqual(self.state(), f"install ok installed {VERSION}")
        self.assertEqual(self.fima("config", "get", "camera.fps", "--db", self.store).stdout.strip(), "30")
        with open(default) as f:
            self.assertIn("--camera /dev/video0", f.read())
        schema = run("sqlite3", self.store, "PRAGMA user_version;").stdout.strip()
        self.assertGreaterEqual(int(schema), 3)
        self.assertTrue(os.path.islink(wants), "still enabled")

        # Removal keeps the store, the user and the conffile; the program is gone.
        self.dpkg("-r", "fima-reader")
        self.assertFalse(os.path.exists(os.path.join(self.root, "usr/bin/fima")))
        self.assertTrue(os.path.isfile(self.store))
        self.assertTrue(os.path.isfile(default))
        self.assertIn("fima-reader:", self.passwd())
        self.assertTrue(self.state().startswith("deinstall ok config-files"), self.state())

        # Purge deletes them.
        self.dpkg("-P", "fima-reader")
        self.assertFalse(os.path.exists(os.path.join(self.root, "var/lib/fima-reader")))
        self.assertFalse(os.path.exists(default))
        self.assertNotIn("fima-reader", self.passwd())
        self.assertNotIn("fima-reader", self.passwd("group"))
        self.assertFalse(os.path.lexists(wants))
        self.assertEqual(self.state(), "")

    def test_a_fresh_install_then_purge_without_a_store(self):
        # Purge must work when the service never ran (no state directory).
        self.dpkg("-i", self.deb)
        self.assertEqual(self.fima("--version").stdout.strip(), f"fima {VERSION}")
        self.dpkg("-P", "fima-reader")
        self.assertNotIn("fima-reader", self.passwd())


class Clients(unittest.TestCase):
    """The client packages installed into a throwaway root (as Install does), the examples built
    against what they installed and run against `fima serve` on the simulated camera."""

    COUNT = 20  # results each example prints

    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="fima-clients-")
        cls.server = soakload.Server(os.path.join(BUILD, "app", "fima"), cls.tmp)
        cls.server.wait_ready()

    @classmethod
    def tearDownClass(cls):
        code, _ = cls.server.stop()
        log = cls.server.log_text()
        cls.server.close()
        shutil.rmtree(cls.tmp)
        if code != 0:
            raise AssertionError(f"fima serve exited with {code} after SIGTERM:\n{log}")

    def setUp(self):
        self.root = tempfile.mkdtemp(prefix="fima-root-")
        self.addCleanup(shutil.rmtree, self.root)
        for d in ("var/lib/dpkg/info", "var/lib/dpkg/updates"):
            os.makedirs(os.path.join(self.root, d))
        open(os.path.join(self.root, "var/lib/dpkg/status"), "w").close()
        self.multiarch = run("dpkg-architecture", "-qDEB_HOST_MULTIARCH").stdout.strip()
        self.libdir = os.path.join(self.root, "usr/lib", self.multiarch)

    def dpkg(self, *args):
        return run("dpkg", f"--root={self.root}", "--force-script-chrootless", "--force-depends",
                   "--force-not-root", "--log=/dev/null", *args)

    def installed(self):
        out = run("dpkg-query", f"--admindir={self.root}/var/lib/dpkg", "-W", "-f=${Package} ${Status}\n",
                  check=False).stdout
        return {line.split(" ", 1)[0]: line.split(" ", 1)[1] for line in out.splitlines() if line}

    def check_output(self, lines):
        """COUNT lines from an example: the reader's results in order, most of them a docking pose of
        the simulated station (its approach starts in view)."""
        self.assertEqual(len(lines), self.COUNT, lines)
        sequences = [int(re.match(r"^#([0-9]+) ", line).group(1)) for line in lines]
        self.assertEqual(sequences, sorted(set(sequences)), "increasing, none twice")
        docking = [line for line in lines if re.fullmatch(
            r"#[0-9]+ 'DAH-pattern' dock x -?[0-9.]+ mm y -?[0-9.]+ mm theta -?[0-9.]+ deg, [0-9]+ ms old", line)]
        self.assertGreaterEqual(len(docking), self.COUNT // 2, lines)

    def run_example(self, *cmd, env=None):
        out = run(*cmd, str(self.server.ports["stream"]), str(self.COUNT), env=env, timeout=60)
        self.check_output(out.stdout.splitlines())

    def test_the_cpp_example_builds_with_cmake_and_pkg_config_and_runs(self):
        self.dpkg("-i", require_deb(self, "libfima-client2"), require_deb(self, "libfima-client-dev"))
        self.assertEqual(self.installed(), {"libfima-client2": "install ok installed",
                                            "libfima-client-dev": "install ok installed"})
        example = os.path.join(SOURCE, "client/examples/cpp")
        env = dict(os.environ, LD_LIBRARY_PATH=self.libdir)

        # CMake: find_package(FimaClient) from the root's /usr, nothing from the source or build tree.
        build = os.path.join(self.root, "example-cmake")
        run("cmake", "-S", example, "-B", build, f"-DCMAKE_PREFIX_PATH={self.root}/usr", "-DCMAKE_BUILD_TYPE=Release",
            "-DCMAKE_FIND_PACKAGE_NO_PACKAGE_REGISTRY=ON")
        with open(os.path.join(build, "CMakeCache.txt")) as f:
            self.assertIn(f"FimaClient_DIR:PATH={self.libdir}/cmake/FimaClient", f.read())
        run("cmake", "--build", build)
        program = os.path.join(build, "dock_client")
        resolved = run("ldd", program, env=env).stdout
        self.assertRegex(resolved, rf"libfima-client\.so\.2 => {re.escape(self.libdir)}/libfima-client\.so\.2 ")
        self.run_example(program, "127.0.0.1", env=env)

        # pkg-config: the flags of fima-client.pc, relocated into the root.
        pc_env = dict(os.environ, PKG_CONFIG_SYSROOT_DIR=self.root,
                      PKG_CONFIG_LIBDIR=os.path.join(self.libdir, "pkgconfig"))
        flags = run("pkg-config", "--cflags", "--libs", "fima-client", env=pc_env).stdout.split()
        self.assertEqual(run("pkg-config", "--modversion", "fima-client", env=pc_env).stdout.strip(), VERSION)
        program = os.path.join(self.root, "dock_client_pc")
        run("c++", "-std=c++20", "-O1", os.path.join(example, "dock_client.cpp"), *flags, "-o", program)
        self.run_example(program, "127.0.0.1", env=env)

        # An unreachable reader: one line, exit 1; bad arguments: exit 2.
        out = run(program, "127.0.0.1", str(soakload.free_port()), "1", env=env, check=False)
        self.assertEqual(out.returncode, 1, out.stdout + out.stderr)
        self.assertIn("refused", out.stderr)
        self.assertEqual(run(program, "127.0.0.1", "70000", env=env, check=False).returncode, 2)

        self.dpkg("-r", "libfima-client-dev", "libfima-client2")
        self.assertFalse(os.path.lexists(os.path.join(self.libdir, "libfima-client.so.2")))
        self.assertFalse(os.path.exists(os.path.join(self.root, "usr/include/fima")))

    def test_the_python_example_runs_with_the_installed_module(self):
        self.dpkg("-i", require_deb(self, "python3-fima-client"))
        self.assertEqual(self.installed(), {"python3-fima-client": "install ok installed"})
        site = os.path.join(self.root, "usr/lib/python3/dist-packages")
        env = dict(os.environ, PYTHONPATH=site)
        where = run(sys.executable, "-c", "import fima_client; print(fima_client.__file__)", env=env,
                    cwd=self.root).stdout.strip()
        self.assertEqual(where, os.path.join(site, "fima_client", "__init__.py"))
        self.run_example(sys.executable, os.path.join(SOURCE, "client/examples/python/dock_client.py"),
                         "127.0.0.1", env=env)
        self.dpkg("-r", "python3-fima-client")
        self.assertFalse(os.path.exists(os.path.join(site, "fima_client")))

    def test_the_examples_are_the_ones_in_the_protocol_document(self):
        with open(os.path.join(SOURCE, "docs/protocol.md")) as f:
            doc = f.read()
        blocks = re.findall(r"^```(?:cpp|python|cmake)\n(.*?)^```$", doc, re.M | re.S)
        for name in ("cpp/dock_client.cpp", "cpp/CMakeLists.txt", "python/dock_client.py"):
            with open(os.path.join(SOURCE, "client/examples", name)) as f:
                self.assertTrue(f.read() in blocks, f"docs/protocol.md shows client/examples/{name} as it is")


def main():
    global BUILD, VERSION, ARCH
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build-dir", required=True)
    parser.add_argument("--version", required=True)
    parser.add_argument("--arch", default=None, help="the package's architecture (default: dpkg's)")
    args, rest = parser.parse_known_args()
    BUILD, VERSION = os.path.abspath(args.build_dir), args.version
    missing = [t for t in TOOLS if shutil.which(t) is None and not os.path.exists(f"/usr/sbin/{t}")]
    if missing:
        print(f"package_test: missing {', '.join(missing)}: run packaging/install-deps.sh", file=sys.stderr)
        return 1
    ARCH = args.arch or run("dpkg", "--print-architecture").stdout.strip()
    program = unittest.main(argv=[sys.argv[0], "-v", *rest], exit=False)
    if program.result.testsRun == 0:
        print("package_test: no test ran", file=sys.stderr)
        return 1
    return 0 if program.result.wasSuccessful() else 1


if __name__ == "__main__":
    sys.exit(main())
