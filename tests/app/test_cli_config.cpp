// Black-box tests of `fima config`, the store's administration command: the real binary on a
// store in a temporary folder. Stores are arranged and checked through fima::server::Store where
// the binary alone cannot show what happened (events to list, "nothing was stored").
#include <gtest/gtest.h>

#include <pwd.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/csv.hpp"
#include "core/marker/marker_ids.hpp"
#include "server/store/store.hpp"
#include "tests/support/cli_runner.hpp"
#include "tests/support/id_collisions.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/support/strings.hpp"

namespace fs = std::filesystem;
using fima::server::Store;
using fima::test::CliRun;
using fima::test::slurp;
using nlohmann::json;

namespace {

using fima::testing::contains;

class CliConfig : public fima::test::Cli {
  protected:
    void SetUp() override {
        Cli::SetUp();
        db_ = path("fima.db");
    }
    // A read opens the store read-only, and SQLite leaves the WAL files such a connection needs
    // (-wal empty, -shm) beside it; the next read-write connection to close removes them.
    bool ignored(const fs::path& file) const override {
        const std::string name = file.filename().string();
        return name.ends_with("-wal") || name.ends_with("-shm");
    }
    // `fima config args... --db <db>`.
    CliRun config(std::vector<std::string> args, const std::string& db = {}) const {
        args.insert(args.begin(), "config");
        args.emplace_back("--db");
        args.push_back(db.empty() ? db_ : db);
        return fima(args);
    }
    // Succeeds, and returns stdout.
    std::string ok(const std::vector<std::string>& args, const std::string& db = {}) const {
        const CliRun r = config(args, db);
        EXPECT_EQ(r.exit_code, 0) << "fima config " << args.front() << ": " << r.err;
        return r.out;
    }
    // Fails with `code`, one line on stderr holding `fragment`.
    void expectFailure(const std::vector<std::string>& args, int code, const std::string& fragment,
                       const std::string& db = {}) const {
        const CliRun r = config(args, db);
        EXPECT_EQ(r.exit_code, code) << r.out << r.err;
        EXPECT_EQ(r.err.rfind("fima: error: ", 0), 0u) << r.err;
        EXPECT_TRUE(contains(r.err, fragment)) << "stderr: " << r.err;
        EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << "stderr: " << r.err;
    }
    // Refused input (exit code 2), and no file written or changed.
    void expectConfigRefused(std::vector<std::string> args, const std::string& fragment) const {
        const std::string before = slurp(db_);
        args.insert(args.begin(), "config");
        args.emplace_back("--db");
        args.push_back(db_);
        expectRefused(args, fragment);
        EXPECT_EQ(slurp(db_), before) << "a refused change changed the store";
    }
    // The stored settings (not the defaults), read through the store itself.
    json storedSettings(const std::string& db = {}) const {
        fima::server::StoreOptions o;
        o.read_only = true;
        auto store = Store::open(db.empty() ? db_ : db, o);
        EXPECT_TRUE(store.ok()) << (store ? "" : store.error().message);
        if (!store) return nullptr;
        return (*store)->exportConfiguration().value()["settings"];
    }
    void writeText(const std::string& name, const std::string& text) const {
        std::ofstream(path(name), std::ios::binary) << text;
    }

    std::string db_;
};

std::vector<json> jsonLines(const std::string& text) {
    std::vector<json> out;
    std::istringstream lines(text);
    for (std::string line; std::getline(lines, line);)
        out.push_back(json::parse(line));
    return out;
}

// Two payloads "ST-nnnnn" whose ArUco id pairs are the same for K (found by search: about 2,500
// payloads give a collision among 4 million pairs).
std::pair<std::string, std::string> collidingPayloads(int id_count) {
    const auto c = fima::test::findIdCollision("ST-", id_count, 100000, 10000);
    if (!c) return {};
    return {c->first, c->second};
}

} // namespace

TEST_F(CliConfig, HelpNamesEverySubcommandAndWhenChangesApply) {
    CliRun r = fima({"config", "--help"});
    ASSERT_EQ(r.exit_code, 0);
    for (const char* part : {"list", "get", "set", "reset", "calibration", "markers", "events", "export", "import",
                             "backup", "next start", "Exit codes"}) {
        EXPECT_TRUE(contains(r.out, part)) << part << "\n" << r.out;
    }
    r = fima({"config", "set", "--help"});
    EXPECT_EQ(r.exit_code, 0);
    EXPECT_TRUE(contains(r.out, "--db")) << r.out;
    EXPECT_TRUE(contains(r.out, "next start")) << r.out;
    EXPECT_EQ(fima({"config"}).exit_code, 2);
    EXPECT_TRUE(contains(fima({"--help"}).out, "config"));
}

TEST_F(CliConfig, SetGetResetRoundTrip) {
    std::string out = ok({"set", "modbus.port", "502"});
    EXPECT_TRUE(contains(out, "modbus.port = 502 (was 1502)")) << out;
    EXPECT_TRUE(contains(out, "next start")) << out;
    EXPECT_EQ(ok({"get", "modbus.port"}), "502\n");
    EXPECT_EQ(storedSettings(), json({{"modbus.port", 502}}));

    // Each type, parsed as the setting's type.
    ok({"set", "camera.gain_db", "2.5"});
    ok({"set", "detector.identify_by_aruco_pair", "false"});
    ok({"set", "light.mode", "on"});
    ok({"set", "camera.device", "replay:/var/lib/fima/frames"});
    ok({"set", "docking.geometry", R"({"target": {"offset_mm": [0, 0, 100]}})"});
    EXPECT_EQ(ok({"get", "camera.gain_db"}), "2.5\n");
    EXPECT_EQ(ok({"get", "detector.identify_by_aruco_pair"}), "false\n");
    EXPECT_EQ(ok({"get", "light.mode"}), "on\n");
    EXPECT_EQ(ok({"get", "light.mode", "--json"}), "\"on\"\n");
    EXPECT_EQ(ok({"get", "camera.device"}), "replay:/var/lib/fima/frames\n");
    EXPECT_EQ(json::parse(ok({"get", "docking.geometry"}))["target"]["offset_mm"], json({0.0, 0.0, 100.0}));
    EXPECT_EQ(ok({"get", "camera.fps"}), "60\n"); // not set: the default

    // list: every key, aligned, with value, default and whether set.
    out = ok({"list"});
    std::istringstream lines(out);
    std::string header, line;
    std::getline(lines, header);
    EXPECT_EQ(header.rfind("KEY", 0), 0u) << out;
    const auto value_column = header.find("VALUE");
    bool seen_port = false;
    int rows = 0;
    while (std::getline(lines, line)) {
        ++rows;
        // Aligned: every value starts in the VALUE column, after at least two spaces.
        EXPECT_EQ(line.substr(value_column - 2, 2), "  ") << line;
        EXPECT_NE(line[value_column], ' ') << line;
        if (line.rfind("modbus.port ", 0) == 0) {
            seen_port = true;
            EXPECT_EQ(line.substr(value_column, 4), "502 ") << line;
            EXPECT_TRUE(contains(line, "1502")) << line;
            EXPECT_TRUE(contains(line, "yes")) << line;
        }
    }
    EXPECT_TRUE(seen_port) << out;
    const auto list = json::parse(ok({"list", "--json"}));
    EXPECT_EQ(static_cast<int>(list.size()), rows);
    std::map<std::string, json> by_key;
    for (const auto& s : list)
        by_key[s["key"]] = s;
    EXPECT_EQ(by_key["modbus.port"]["value"], 502);
    EXPECT_EQ(by_key["modbus.port"]["default"], 1502);
    EXPECT_EQ(by_key["modbus.port"]["set"], true);
    EXPECT_EQ(by_key["camera.fps"]["set"], false);
    EXPECT_EQ(by_key["camera.fps"]["type"], "int");

    out = ok({"reset", "modbus.port"});
    EXPECT_TRUE(contains(out, "modbus.port = 1502, the default (was 502)")) << out;
    EXPECT_EQ(ok({"get", "modbus.port"}), "1502\n");
    EXPECT_FALSE(storedSettings().contains("modbus.port"));
}

TEST_F(CliConfig, BadValuesAndUnknownKeysAreRefusedAndNothingIsStored) {
    // On a store that does not exist yet: refused, and no store is left behind.
    expectConfigRefused({"set", "camera.fps", "500"},
                        "camera.fps: 500 is not allowed (out of range): an integer from 1 to 240");
    expectConfigRefused({"set", "web.port", "1502"},
                        "are both 1502: the web, Modbus and stream listeners need different ports");
    EXPECT_FALSE(fs::exists(db_));

    ok({"set", "camera.fps", "25"});
    expectConfigRefused({"set", "camera.fps", "abc"}, "not an integer");
    expectConfigRefused({"set", "camera.fps", "30.0"}, "not an integer");
    expectConfigRefused({"set", "camera.gain_db", "loud"}, "not a number");
    expectConfigRefused({"set", "detector.identify_by_aruco_pair", "yes"}, "true or false");
    expectConfigRefused({"set", "light.mode", "blink"}, "one of off, on, strobe");
    expectConfigRefused({"set", "web.bind", "nowhere"}, "'nowhere' is not an IP address");
    expectConfigRefused({"set", "docking.geometry", "{not json"}, "docking.geometry");
    expectConfigRefused({"set", "modbus.prot", "502"}, "unknown setting 'modbus.prot'");
    expectConfigRefused({"set", "modbus.prot", "502"}, "did you mean modbus.port?");
    expectConfigRefused({"get", "fps"}, "did you mean camera.fps or web.stream_fps?"); // every key ending so
    expectConfigRefused({"reset", "no.such.key"}, "unknown setting 'no.such.key'");
    expectConfigRefused({"set", "camera.fps"}, "value");
    EXPECT_EQ(storedSettings(), json({{"camera.fps", 25}}));
    EXPECT_EQ(ok({"get", "camera.fps"}), "25\n");
}

TEST_F(CliConfig, GetOnAMissingStoreCreatesNoFile) {
    for (const std::vector<std::string>& read : {std::vector<std::string>{"get", "camera.fps"},
                                                 {"list"},
                                                 {"reset", "camera.fps"},
                                                 {"export"},
                                                 {"events"},
                                                 {"calibration", "list"},
                                                 {"calibration", "activate", "1"},
                                                 {"markers", "list"},
                                                 {"markers", "remove", "ST-1"},
                                                 {"markers", "collisions"},
                                                 {"backup", path("copy.db")}}) {
        expectFailure(read, 1, "no store at " + db_);
        EXPECT_TRUE(fs::is_empty(dir_)) << read.front() << " left a file behind";
    }
    expectFailure({"get", "camera.fps"}, 1, "the folder " + path("no/such") + " does not exist",
                  path("no/such/fima.db"));
    expectFailure({"set", "camera.fps", "30"}, 1, path("no/such/fima.db") + ": cannot open the store: the folder",
                  path("no/such/fima.db"));
    EXPECT_TRUE(fs::is_empty(dir_));
}

TEST_F(CliConfig, ADamagedOrWrongFileIsReportedAndLeftAsItIs) {
    const std::string garbage(8192, 'x');
    writeText("fima.db", garbage);
    expectFailure({"get", "camera.fps"}, 1, db_);
    expectFailure({"set", "camera.fps", "30"}, 1, db_);
    expectFailure({"list"}, 1, "not a database");
    EXPECT_EQ(slurp(db_), garbage);
    expectFailure({"list"}, 1, "a folder, not a store file", dir_.string());
}

TEST_F(CliConfig, ACalibrationIsAddedActivatedListedAndShown) {
    const json calibration = fima::server::testing::sampleCalibration(1000);
    writeText("lab.json", calibration.dump(2));
    std::string out = ok({"calibration", "add", path("lab.json")});
    EXPECT_TRUE(contains(out, "added calibration 1 'lab': 1280x720 px, fx 1000.0, rms 0.210 px")) << out;
    EXPECT_TRUE(contains(out, "fima config calibration activate 1")) << out;
    writeText("second.json", fima::server::testing::sampleCalibration(1200).dump());
    out = ok({"calibration", "add", path("second.json"), "--name", "bay 2, 2024", "--activate"});
    EXPECT_TRUE(contains(out, "added calibration 2 'bay 2, 2024'")) << out;
    EXPECT_TRUE(contains(out, "active")) << out;

    out = ok({"calibration", "list"});
    EXPECT_TRUE(contains(out, "ID  CAMERA  ACTIVE  NAME")) << out;
    EXPECT_TRUE(contains(out, "1   1               lab ")) << out;
    EXPECT_TRUE(contains(out, "2   1       *       bay 2, 2024")) << out;

    out = ok({"calibration", "activate", "1"});
    EXPECT_TRUE(contains(out, "calibration 1 'lab' is the active one")) << out;
    EXPECT_TRUE(contains(out, "next start")) << out;
    const auto list = json::parse(ok({"calibration", "list", "--json"}));
    ASSERT_EQ(list.size(), 2u);
    EXPECT_EQ(list[0]["active"], true);
    EXPECT_EQ(list[1]["active"], false);

    out = ok({"calibration", "show", "1"});
    EXPECT_TRUE(contains(out, "calibration 1 'lab' (active)")) << out;
    EXPECT_TRUE(contains(out, "fx 1000.00 px, fy 1000.00 px, cx 640.00 px, cy 360.00 px")) << out;
    EXPECT_TRUE(contains(out, "distortion k1 -0.10000 k2 0.05000")) << out;
    EXPECT_EQ(json::parse(ok({"calibration", "show", "1", "--json"})), calibration);

    expectConfigRefused({"calibration", "remove", "1"}, "calibration 1 is the active one: activate another first");
    expectConfigRefused({"calibration", "show", "9"}, "no calibration with id 9");
    expectConfigRefused({"calibration", "activate", "9"}, "no calibration with id 9");
    expectConfigRefused({"calibration", "show", "one"}, "one");
    EXPECT_TRUE(contains(ok({"calibration", "remove", "2"}), "removed calibration 2 'bay 2, 2024'"));
    EXPECT_EQ(json::parse(ok({"calibration", "list", "--json"})).size(), 1u);
}

// Several cameras (docs/store.md "Several cameras"): --camera K sets, gets, lists and resets
// camera K's own values; the reader's keys are refused for another camera; calibrations by camera.
TEST_F(CliConfig, EachCameraHasItsOwnValuesAndCalibrations) {
    std::string out = ok({"set", "camera.exposure_us", "4000", "--camera", "2"});
    EXPECT_TRUE(contains(out, "camera.exposure_us = 4000 (was 2000)")) << out;
    EXPECT_EQ(ok({"get", "camera.exposure_us", "--camera", "2"}), "4000\n");
    EXPECT_EQ(ok({"get", "camera.exposure_us"}), "2000\n");         // camera 1's: not changed
    EXPECT_EQ(ok({"get", "log.level", "--camera", "2"}), "info\n"); // the reader's, read for any camera
    expectConfigRefused({"set", "log.level", "debug", "--camera", "2"}, "log.level is the reader's");
    expectConfigRefused({"set", "camera.fps", "30", "--camera", "5"}, "--camera");
    const auto listed = json::parse(ok({"list", "--camera", "2", "--json"}));
    bool exposure = false;
    for (const auto& row : listed) {
        EXPECT_TRUE(row["key"].get<std::string>().rfind("camera.", 0) == 0 ||
                    row["key"].get<std::string>().rfind("light.", 0) == 0 || row["key"] == "docking.geometry")
            << row["key"];
        if (row["key"] == "camera.exposure_us") exposure = row["value"] == 4000 && row["set"] == true;
    }
    EXPECT_TRUE(exposure) << listed.dump();
    ok({"reset", "camera.exposure_us", "--camera", "2"});
    EXPECT_EQ(ok({"get", "camera.exposure_us", "--camera", "2"}), "2000\n");

    writeText("front.json", fima::server::testing::sampleCalibration(1000).dump());
    writeText("rear.json", fima::server::testing::sampleCalibration(1100).dump());
    ok({"calibration", "add", path("front.json"), "--activate"});
    out = ok({"calibration", "add", path("rear.json"), "--activate", "--camera", "2"});
    EXPECT_TRUE(contains(out, "added calibration 2 'rear'")) << out;
    const auto cals = json::parse(ok({"calibration", "list", "--json"}));
    ASSERT_EQ(cals.size(), 2u);
    EXPECT_EQ(cals[0]["camera"], 1);
    EXPECT_EQ(cals[1]["camera"], 2);
    EXPECT_EQ(cals[0]["active"], true); // each camera's own active one
    EXPECT_EQ(cals[1]["active"], true);
}

TEST_F(CliConfig, BadCalibrationFilesAreRefused) {
    expectFailure({"calibration", "add", path("missing.json")}, 1, path("missing.json") + ": no such file");
    EXPECT_TRUE(fs::is_empty(dir_));
    writeText("text.json", "this is not JSON");
    expectConfigRefused({"calibration", "add", path("text.json")}, "text.json: calibration: not valid JSON");
    json c = fima::server::testing::sampleCalibration();
    c["format"] = "fima-calibration/2";
    writeText("v2.json", c.dump());
    expectConfigRefused({"calibration", "add", path("v2.json")}, "v2.json: calibration:");
    c = fima::server::testing::sampleCalibration();
    c["camera_matrix"][0][2] = 5000;
    writeText("outside.json", c.dump());
    expectConfigRefused({"calibration", "add", path("outside.json")}, "principal point");
    c = fima::server::testing::sampleCalibration();
    c.erase("distortion");
    writeText("nodist.json", c.dump());
    expectConfigRefused({"calibration", "add", path("nodist.json")}, "distortion");
    // The store's own rules apply too (image sizes up to 16384), and a store this command had
    // created for it is removed again.
    c = fima::server::testing::sampleCalibration();
    c["image_size"]["width"] = 20000;
    writeText("huge.json", c.dump());
    expectConfigRefused({"calibration", "add", path("huge.json")}, "image_size.width");
    EXPECT_FALSE(fs::exists(db_));

    writeText("lab.json", fima::server::testing::sampleCalibration().dump());
    ok({"calibration", "add", path("lab.json")});
    expectConfigRefused({"calibration", "add", path("lab.json")}, "calibration name 'lab' is taken");
    expectFailure({"calibration", "add", dir_.string()}, 1, "a folder, not a file");
}

TEST_F(CliConfig, MarkersImportWarnsOfCollisionsAndCollisionsListsThem) {
    const auto [first, second] = collidingPayloads(fima::marker::kDefaultIdCount);
    ASSERT_FALSE(first.empty());
    const auto ids = fima::marker::markerIds(first, fima::marker::kDefaultIdCount).value();
    const std::string ids_text = std::to_string(ids.top_right) + "/" + std::to_string(ids.bottom_left);
    writeText("plant.csv", "payload,name,note\n" + first + ",Press line 1\n" + second +
                               ",Press line 2\nDAH-pattern,\"Halle 3, Tor 2\",\"says \"\"hi\"\"\"\nST-A\nST-B,,\n");

    CliRun r = config({"markers", "import", path("plant.csv")});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_TRUE(contains(r.out, "5 added, 0 updated, 0 refused")) << r.out;
    EXPECT_TRUE(
        contains(r.err, "fima: warning: stations " + first + ", " + second + " share the ArUco ids " + ids_text))
        << r.err;

    r = config({"markers", "collisions"});
    EXPECT_EQ(r.exit_code, 1) << "collisions found: exit code 1";
    EXPECT_TRUE(contains(r.out, "1 id pair is shared (K = 2023)")) << r.out;
    EXPECT_TRUE(contains(r.out, ids_text + "  " + first + ", " + second)) << r.out;
    const auto found = json::parse(config({"markers", "collisions", "--json"}).out);
    EXPECT_EQ(found["id_count"], 2023);
    ASSERT_EQ(found["collisions"].size(), 1u);
    EXPECT_EQ(found["collisions"][0]["payloads"], json({first, second}));

    // The list, as a table and as CSV that reads back.
    const std::string table = ok({"markers", "list"});
    EXPECT_TRUE(contains(table, "DAH-pattern  134/479")) << table;
    EXPECT_TRUE(contains(table, "Halle 3, Tor 2")) << table;
    const auto rows = fima::parseCsv(ok({"markers", "list", "--csv"})).value();
    ASSERT_EQ(rows.size(), 6u);
    EXPECT_EQ(rows[0].fields, (std::vector<std::string>{"payload", "name", "note"}));
    EXPECT_EQ(rows[1].fields, (std::vector<std::string>{"DAH-pattern", "Halle 3, Tor 2", "says \"hi\""}));

    // All or nothing: registered payloads, a payload twice, a bad row.
    expectConfigRefused({"markers", "import", path("plant.csv")},
                        "plant.csv: line 2: payload '" + first + "' is already registered");
    writeText("twice.csv", "ST-NEW\nST-C\nST-C\n");
    expectConfigRefused({"markers", "import", path("twice.csv")},
                        "twice.csv: line 3: payload 'ST-C' appears twice in the file: nothing imported");
    writeText("wide.csv", "ST-D,a,b,c\n");
    expectConfigRefused({"markers", "import", path("wide.csv")}, "line 1: 4 fields");
    expectFailure({"markers", "import", path("missing.csv")}, 1, "missing.csv: no such file");
    EXPECT_EQ(fima::parseCsv(ok({"markers", "list", "--csv"})).value().size(), 6u);

    writeText("renamed.csv", "ST-A,Dock A\n");
    EXPECT_TRUE(contains(ok({"markers", "import", path("renamed.csv"), "--update"}), "0 added, 1 updated"));
    EXPECT_TRUE(contains(ok({"markers", "list"}), "Dock A"));

    EXPECT_TRUE(contains(ok({"markers", "remove", second}), "removed '" + second + "'"));
    r = config({"markers", "collisions"});
    EXPECT_EQ(r.exit_code, 0);
    EXPECT_TRUE(contains(r.out, "no id collisions")) << r.out;
    r = config({"markers", "add", second, "--name", "Press line 2"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_TRUE(contains(r.err, "share the ArUco ids " + ids_text)) << "adding a colliding station warns: " << r.err;
    expectConfigRefused({"markers", "add", second}, "is already registered");
    expectConfigRefused({"markers", "remove", "ST-NONE"}, "payload 'ST-NONE' is not registered");
}

TEST_F(CliConfig, ExportThenImportIntoANewStoreReproducesTheConfiguration) {
    ok({"set", "modbus.port", "502"});
    ok({"set", "camera.fps", "30"});
    ok({"set", "light.mode", "off"});
    writeText("lab.json", fima::server::testing::sampleCalibration().dump());
    ok({"calibration", "add", path("lab.json"), "--activate"});
    ok({"markers", "add", "ST-001", "--name", "Dock 1", "--note", "north wall"});
    const std::string exported = ok({"export"});
    const auto doc = json::parse(exported);
    EXPECT_EQ(doc["format"], "fima-config/1");
    writeText("config.json", exported);

    const std::string copy = path("copy.db");
    const CliRun r = config({"import", path("config.json")}, copy);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_TRUE(contains(r.out, "3 settings, 1 calibrations, 1 stations")) << r.out;
    EXPECT_EQ(storedSettings(copy), doc["settings"]);
    EXPECT_EQ(ok({"get", "modbus.port"}, copy), "502\n");
    const auto again = json::parse(ok({"export"}, copy));
    EXPECT_EQ(again["settings"], doc["settings"]);
    EXPECT_EQ(again["calibrations"], doc["calibrations"]);
    EXPECT_EQ(again["markers"], doc["markers"]);

    // A bad document changes nothing and creates no store.
    writeText("bad.json", "{\"format\": \"fima-config/1\"");
    expectConfigRefused({"import", path("bad.json")}, "bad.json: not JSON");
    json wrong = doc;
    wrong["settings"]["camera.fps"] = 999;
    writeText("wrong.json", wrong.dump());
    expectConfigRefused({"import", path("wrong.json")}, "wrong.json: settings: camera.fps: 999 is not allowed");
    const CliRun fresh = config({"import", path("wrong.json")}, path("fresh.db"));
    EXPECT_EQ(fresh.exit_code, 2);
    EXPECT_FALSE(fs::exists(path("fresh.db")));
    EXPECT_EQ(storedSettings(), doc["settings"]);
}

TEST_F(CliConfig, ABackupOpensAsAStore) {
    ok({"set", "modbus.port", "502"});
    ok({"markers", "add", "ST-001"});
    const std::string out = ok({"backup", path("backup.db")});
    EXPECT_TRUE(contains(out, "backed up " + db_ + " to " + path("backup.db"))) << out;
    {
        fima::server::StoreOptions o;
        o.read_only = true;
        auto store = Store::open(path("backup.db"), o);
        ASSERT_TRUE(store.ok()) << store.error().message;
        EXPECT_TRUE((*store)->integrityCheck().ok());
        EXPECT_EQ((*store)->setting(fima::server::setting::kModbusPort).value(), 502);
        EXPECT_EQ((*store)->markers().value().size(), 1u);
    }
    EXPECT_EQ(ok({"get", "modbus.port"}, path("backup.db")), "502\n");

    expectConfigRefused({"backup", path("backup.db")}, "backup.db exists: choose another name, or --force");
    ok({"set", "modbus.port", "503"});
    ok({"backup", path("backup.db"), "--force"});
    EXPECT_EQ(ok({"get", "modbus.port"}, path("backup.db")), "503\n");
    expectConfigRefused({"backup", db_, "--force"}, "a backup cannot overwrite the store itself");
    expectFailure({"backup", path("no/such/backup.db")}, 1, "the folder " + path("no/such") + " does not exist");
}

// A store the user cannot write: `set` is refused with the store's message and the file is left
// as it was. Permissions do not bind root (CI runs as root), so the command runs as user nobody.
TEST_F(CliConfig, AReadOnlyStoreRefusesChangesCleanly) {
    ok({"set", "camera.fps", "25"});
    ASSERT_EQ(::chmod(dir_.c_str(), 0777), 0); // for the command's output files
    ASSERT_EQ(::chmod(db_.c_str(), 0444), 0);
    const std::string before = slurp(db_);
    const std::string answer = fima::server::testing::runUnprivileged([&] {
        const CliRun r = config({"set", "camera.fps", "30"});
        const CliRun g = config({"get", "camera.fps"});
        return std::to_string(r.exit_code) + "\n" + r.err + g.out;
    });
    if (answer == "cannot drop privileges") GTEST_SKIP() << "running as root and cannot become user nobody";
    if (answer.rfind("126\n", 0) == 0 || answer.rfind("127\n", 0) == 0) {
        GTEST_SKIP() << "user nobody cannot run " << FIMA_BINARY << ": " << answer;
    }
    EXPECT_EQ(answer.rfind("1\nfima: error: " + db_ + ": the store file is read-only for this user", 0), 0u) << answer;
    EXPECT_EQ(std::count(answer.begin(), answer.end(), '\n'), 3) << "one line of error, then the value: " << answer;
    EXPECT_TRUE(contains(answer, "\n25\n")) << "the store reads as before: " << answer;
    EXPECT_EQ(slurp(db_), before);
    EXPECT_EQ(storedSettings(), json({{"camera.fps", 25}}));
}

// Every command that only reads works in a folder the user cannot write (SQLite cannot make the
// store's -shm there): as user nobody on a folder of mode 0555 (permissions do not bind root, which
// CI runs as), and as root on a folder with the immutable attribute when chattr can set it.
TEST_F(CliConfig, ReadsWorkInAFolderThatCannotBeWritten) {
    const std::string folder = path("ro");
    const std::string db = folder + "/fima.db";
    ASSERT_TRUE(fs::create_directory(folder));
    ok({"set", "camera.fps", "25"}, db);
    ok({"markers", "add", "ST-1", "--name", "Bay 1"}, db);
    const std::string backup = path("copy.db");
    const auto reads = [&] {
        std::string out;
        for (const auto& args : std::vector<std::vector<std::string>>{{"get", "camera.fps"},
                                                                      {"list", "--json"},
                                                                      {"markers", "list", "--csv"},
                                                                      {"calibration", "list"},
                                                                      {"events", "--format", "jsonl"},
                                                                      {"export"},
                                                                      {"backup", backup, "--force"}}) {
            const CliRun r = config(args, db);
            out += args.front() + " " + std::to_string(r.exit_code) + " " + r.err + "\n";
            if (args.front() == "get") out += r.out;
        }
        return out;
    };
    const std::string expected = "get 0 \n25\nlist 0 \nmarkers 0 \ncalibration 0 \nevents 0 \nexport 0 \nbackup 0 \n";
    const std::string before = slurp(db);

    ASSERT_EQ(::chmod(dir_.c_str(), 0777), 0); // for the command's output files and the backup
    ASSERT_EQ(::chmod(db.c_str(), 0666), 0);
    ASSERT_EQ(::chmod(folder.c_str(), 0555), 0);
    const std::string answer = fima::server::testing::runUnprivileged(reads);
    ::chmod(folder.c_str(), 0755);
    if (answer == "cannot drop privileges") GTEST_SKIP() << "running as root and cannot become user nobody";
    EXPECT_EQ(answer, expected);
    EXPECT_EQ(slurp(db), before);
    EXPECT_FALSE(fs::exists(db + "-shm"));

    const auto chattr = [&](const char* flag) {
        const std::string cmd = std::string("chattr ") + flag + " " + fima::test::quote(folder) + " 2>/dev/null";
        return std::system(cmd.c_str()) == 0; // NOLINT(concurrency-mt-unsafe): one test thread
    };
    if (::geteuid() == 0 && chattr("+i")) {
        const std::string as_root = reads();
        EXPECT_TRUE(chattr("-i"));
        EXPECT_EQ(as_root, expected);
        EXPECT_EQ(slurp(db), before);
    }
}

TEST_F(CliConfig, EventsAreFilteredAndExported) {
    {
        auto store = Store::open(db_).value();
        using fima::server::EventLevel;
        ASSERT_TRUE(store->appendEvents({
            {0, 1714564800000, EventLevel::Info, "service", "starting, store fima.db", std::nullopt},
            {0, 1714564860000, EventLevel::Warning, "camera", "no frame for 2 s", json({{"device", "/dev/video0"}})},
            {0, 1714564920000, EventLevel::Error, "modbus", "cannot listen on 502", std::nullopt},
        }));
    }
    std::string out = ok({"events"});
    std::istringstream lines(out);
    std::vector<std::string> rows;
    for (std::string line; std::getline(lines, line);)
        rows.push_back(line);
    ASSERT_EQ(rows.size(), 4u) << out;
    EXPECT_EQ(rows[0].rfind("TIME (UTC)                LEVEL    SOURCE   MESSAGE", 0), 0u) << out;
    EXPECT_EQ(rows[1], "2024-05-01T12:02:00.000Z  error    modbus   cannot listen on 502") << out;
    EXPECT_EQ(rows[2], "2024-05-01T12:01:00.000Z  warning  camera   no frame for 2 s {\"device\":\"/dev/video0\"}");

    out = ok({"events", "--level", "warning", "--oldest-first"});
    EXPECT_FALSE(contains(out, "starting")) << out;
    EXPECT_LT(out.find("no frame"), out.find("cannot listen")) << out;
    out = ok({"events", "--since", "2024-05-01T12:01:00Z"});
    EXPECT_FALSE(contains(out, "starting")) << out;
    EXPECT_TRUE(contains(out, "no frame")) << out;
    EXPECT_EQ(ok({"events", "--since", "2024-05-01T14:01:30+02:00"}), ok({"events", "--since", "1714564890000"}));
    EXPECT_TRUE(contains(ok({"events", "--source", "camera"}), "no frame"));
    EXPECT_FALSE(contains(ok({"events", "--source", "camera"}), "modbus"));

    const auto objects = jsonLines(ok({"events", "--format", "jsonl"}));
    ASSERT_EQ(objects.size(), 3u);
    EXPECT_EQ(objects[1]["data"]["device"], "/dev/video0");
    out = ok({"events", "--format", "csv"});
    EXPECT_EQ(out.rfind("id,time_ms,time_utc,level,source,message,data", 0), 0u) << out;
    EXPECT_EQ(fima::parseCsv(out).value().size(), 4u);

    const CliRun limited = config({"events", "--limit", "1", "--format", "jsonl"});
    EXPECT_EQ(limited.exit_code, 0);
    EXPECT_EQ(jsonLines(limited.out).size(), 1u);
    EXPECT_TRUE(contains(limited.err, "the newest 1 events only")) << limited.err;
    const CliRun all = config({"events", "--limit", "3"});
    EXPECT_EQ(all.exit_code, 0);
    EXPECT_EQ(all.err, "") << "three events, a limit of three: nothing was left out";
    EXPECT_TRUE(contains(ok({"events", "--since", "2030-01-01"}), "no events"));

    expectConfigRefused({"events", "--since", "yesterday"}, "--since: 'yesterday' is not a time");
    expectConfigRefused({"events", "--since", "2024-02-30"}, "is not a time");
    expectConfigRefused({"events", "--since", "2024-05-01T25:00"}, "is not a time");
    expectConfigRefused({"events", "--level", "loud"}, "--level");
    expectConfigRefused({"events", "--format", "xml"}, "--format");
    expectConfigRefused({"events", "--limit", "0"}, "--limit");
}

namespace {

// A valid calibration (as text) with a field "extra" of `inner` arrays inside one another, closed
// or not.
std::string deepCalibrationText(std::size_t inner, bool close = true) {
    std::string text = fima::server::testing::sampleCalibration().dump();
    text.pop_back();
    return text + ",\"extra\":" + std::string(inner, '[') + (close ? std::string(inner, ']') + "}" : "");
}

// The OS user fima config runs as, as its events name it.
std::string osUserName() {
    passwd entry{};
    passwd* found = nullptr;
    std::vector<char> buffer(16384);
    if (getpwuid_r(geteuid(), &entry, buffer.data(), buffer.size(), &found) == 0 && found != nullptr)
        return found->pw_name;
    return "uid " + std::to_string(geteuid());
}

} // namespace

TEST_F(CliConfig, JsonNestedDeeperThan64IsRefusedInEveryFileAndValue) {
    // A backup whose calibration holds a field 100 000 deep (it crashed a recursive dump), 1 000
    // deep, or 100 000 brackets never closed: refused by the limit, exit code 2, no store made.
    const std::string head = R"({"format": "fima-config/1", "settings": {}, "markers": [], )"
                             R"("calibrations": [{"name": "x", "calibration": )";
    writeText("deep.json", head + deepCalibrationText(100'000) + "}]}");
    writeText("thousand.json", head + deepCalibrationText(1'000) + "}]}");
    writeText("open.json", std::string(100'000, '['));
    for (const char* file : {"deep.json", "thousand.json", "open.json"})
        expectConfigRefused({"import", path(file)}, std::string(file) + ": JSON nested deeper than 64 levels");
    EXPECT_FALSE(fs::exists(db_));
    // At the limit, a backup is taken (document, calibrations, one, its calibration: 4 levels).
    writeText("sixty-four.json", head + deepCalibrationText(60) + "}]}");
    EXPECT_TRUE(contains(ok({"import", path("sixty-four.json")}), "1 calibrations"));

    writeText("deep-cal.json", deepCalibrationText(100'000));
    expectConfigRefused({"calibration", "add", path("deep-cal.json")},
                        "deep-cal.json: calibration: JSON nested deeper than 64 levels");
    expectConfigRefused({"set", "docking.geometry", std::string(65, '[') + std::string(65, ']')},
                        "docking.geometry: JSON nested deeper than 64 levels");
}

TEST_F(CliConfig, EveryChangeLeavesAnEventNamingTheOsUser) {
    writeText("lab.json", fima::server::testing::sampleCalibration(1000).dump());
    writeText("stations.csv", "ST-010,Bay 10\nST-011\n");
    ok({"set", "camera.fps", "30"});
    ok({"reset", "camera.fps"});
    ok({"calibration", "add", path("lab.json"), "--activate"});
    ok({"calibration", "add", path("lab.json"), "--name", "spare"});
    ok({"calibration", "activate", "2"});
    ok({"calibration", "remove", "1"});
    ok({"markers", "add", "ST-001", "--name", "Press 1"});
    ok({"markers", "remove", "ST-001"});
    ok({"markers", "import", path("stations.csv")});
    writeText("config.json", ok({"export"}));
    ok({"import", path("config.json")});
    // Refused changes and reads leave none.
    expectConfigRefused({"set", "camera.fps", "500"}, "camera.fps");
    ok({"list"});

    auto store = Store::open(db_).value();
    fima::server::EventFilter filter;
    filter.source = "config";
    filter.oldest_first = true;
    const auto events = store->events(filter).value();
    std::vector<std::string> messages;
    for (const auto& e : events) {
        EXPECT_EQ(e.level, fima::server::EventLevel::Info);
        EXPECT_GT(e.time_ms, 1'700'000'000'000);
        messages.push_back(e.message);
    }
    const std::string who = "'" + osUserName() + "' ";
    const std::vector<std::string> expected{
        who + "set camera.fps = 30 (was 60) (fima config)",
        who + "reset camera.fps to its default (fima config)",
        who + "added calibration 1 'lab' as the active one (fima config)",
        who + "added calibration 2 'spare' (fima config)",
        who + "activated calibration 2 'spare' (fima config)",
        who + "removed calibration 1 'lab' (fima config)",
        who + "registered marker 'ST-001' (fima config)",
        who + "removed marker 'ST-001' (fima config)",
        who + "imported markers from stations.csv: 2 added, 0 updated (fima config)",
        who + "restored the configuration backup config.json (settings, calibrations and markers replaced) "
              "(fima config)",
    };
    EXPECT_EQ(messages, expected);

    // Kept whatever log.level says: a setting does not silence the audit trail.
    ok({"set", "log.level", "warning"});
    ok({"markers", "add", "ST-002"});
    EXPECT_EQ(store->events(filter).value().size(), expected.size() + 2);
}
