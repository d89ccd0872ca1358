#!/usr/bin/python3
"""Tests of the Debian package fima-reader (packaging/, cmake/FimaPackaging.cmake, docs/deploy.md).

Build   runs cpack in the build tree (the ctest fixture the others need).
Contents lists the package with dpkg-deb: every file, its mode and owner, the control files and
        conffiles, the unit's fields, the udev rule, the default options, the man page.
Lintian runs lintian: no error, and no warning beyond the ones listed in LINTIAN_ALLOWED with
        their reasons.
Unit    runs systemd-analyze verify on the unit as installed, and its security rating.
Install installs into a throwaway root with a fresh dpkg database (dpkg --root, maintainer
        scripts run chrootless with DPKG_ROOT, as Debian supports): the user, the enabled unit,
        `fima --version` from it (with the build machine's libraries: the root has no others); an upgrade from a previous build keeps the store and a local
        change to the conffile; removal keeps the store; purge deletes it, the user and the group.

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

BUILD = None
VERSION = None
ARCH = None
TOOLS = ("cpack", "dpkg", "dpkg-deb", "lintian", "systemd-analyze", "groff", "man", "systemd-sysusers",
         "deb-systemd-helper", "userdel", "groupdel", "sqlite3")

# lintian warnings (and infos) this package has on purpose: tag -> why. Anything else fails.
LINTIAN_ALLOWED = {
    # I: the service is systemd's only: Type=notify, the watchdog and the sandbox (docs/deploy.md
    # §2) have no sysvinit equivalent, so there is no init.d script to ship.
    "package-supports-alternative-init-but-no-init.d-script",
    # I: the build's compile flags are the project's (cmake/FimaCompileOptions.cmake), not
    # dpkg-buildflags': -D_FORTIFY_SOURCE=2 would recompile every target with -Werror and clash
    # with the sanitizer builds; left for a change of the compile options of its own.
    "hardening-no-fortify-functions",
}


def run(*cmd, check=True, **kw):
    out = subprocess.run(list(cmd), capture_output=True, text=True, **kw)
    if check and out.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} exited with {out.returncode}:\n{out.stdout}{out.stderr}")
    return out


def deb_path():
    return os.path.join(BUILD, "packages", f"fima-reader_{VERSION}_{ARCH}.deb")


def require_deb(test):
    if not os.path.isfile(deb_path()):
        test.fail(f"no package {deb_path()}: the Build test (ctest fixture) did not make it")
    return deb_path()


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
    def test_cpack_writes_the_package(self):
        if os.path.exists(deb_path()):
            os.remove(deb_path())
        run("cpack", "--config", os.path.join(BUILD, "CPackConfig.cmake"), cwd=BUILD)
        self.assertTrue(os.path.isfile(deb_path()), os.listdir(os.path.join(BUILD, "packages")))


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
        listing = run("dpkg-deb", "-c", self.deb).stdout.splitlines()
        files = {}
        for line in listing:
            mode, owner, _size, _date, _time, path, *rest = line.split()
            self.assertEqual(owner, "root/root", line)
            self.assertEqual(rest, [], f"no links expected: {line}")
            path = path[1:].rstrip("/") or "/"
            if mode.startswith("d"):
                self.assertEqual(mode, "drwxr-xr-x", line)
            else:
                files[path] = mode
        self.assertEqual(files, self.EXPECTED)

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
        tar = subprocess.run(["dpkg-deb", "--ctrl-tarfile", self.deb], capture_output=True, check=True).stdout
        listing = subprocess.run(["tar", "-tvf", "-"], input=tar, capture_output=True, check=True).stdout.decode()
        modes = {line.split()[-1].lstrip("./"): line.split()[0] for line in listing.splitlines()
                 if not line.startswith("d")}
        self.assertEqual(modes, {"control": "-rw-r--r--", "md5sums": "-rw-r--r--", "conffiles": "-rw-r--r--",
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


class Lintian(unittest.TestCase):
    def test_no_errors_and_only_explained_warnings(self):
        deb = require_deb(self)
        out = run("lintian", "--display-info", "--no-cfg", "--tag-display-limit", "0", deb, check=False)
        tags = [line for line in out.stdout.splitlines() if re.match(r"^[EWIXP]: ", line)]
        errors = [t for t in tags if t.startswith("E: ")]
        self.assertEqual(errors, [], out.stdout)
        self.assertIn(out.returncode, (0, 2), out.stdout + out.stderr)  # 2: tags found at all
        unexplained = [t for t in tags if t.split()[2] not in LINTIAN_ALLOWED]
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
