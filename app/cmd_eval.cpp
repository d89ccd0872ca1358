#include "app/cmd_eval.hpp"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include <zlib.h>

#include "app/cli_support.hpp"
#include "app/progress_bar.hpp"
#include "core/common/heap.hpp"
#include "eval/docking.hpp"
#include "eval/pose_validity.hpp"
#include "eval/report.hpp"
#include "eval/table1.hpp"

namespace fima::app {
namespace {

namespace fs = std::filesystem;

struct Table1Args {
    std::string dataset = "eval-dataset";
    std::string out_dir = "eval-results";
    std::string size = "50mm";
    int views = 25;
    int occluded = 1000;
    int occluders = 10;
    std::uint32_t seed = 2023;
    double min_distance = 50;
    double max_distance = 250;
    double max_tilt = 45;
    bool visible_camera = false;
    bool lights_off = false;
    bool no_save = false;
    bool regenerate = false;
    bool quiet = false;
};

Status writeText(const fs::path& path, const std::string& text) { return writeFileAtomic(path, text); }

std::string joined(const std::vector<std::string>& names) {
    std::string out;
    for (const auto& n : names)
        out += (out.empty() ? "" : ", ") + n;
    return out;
}

// The evaluation's goal for the reader FiMa ships (eval::goalVerdict).
std::string goalLine(const std::vector<eval::Table1Row>& rows) {
    const eval::GoalVerdict v = eval::goalVerdict(rows);
    if (!v.has_dah) return "goal: no DAH row";
    std::string verdict = v.met() ? "met" : "NOT met";
    if (v.rates_met && v.behind.empty() && !v.tied_at_full.empty()) verdict = "met but for a tie at 100%";
    std::string detail = "clean " + eval::percent(v.clean) + ", occluded " + eval::percent(v.occluded) + ", wrong " +
                         std::to_string(v.wrong);
    if (!v.behind.empty()) detail += ", not strictly ahead of: " + joined(v.behind);
    if (!v.tied_at_full.empty()) {
        detail += ", tied at 100% (every image read by both; no reader can lead there) in a column with: " +
                  joined(v.tied_at_full);
    }
    if (v.behind.empty() && v.tied_at_full.empty()) detail += ", ahead of every other marker";
    return "goal (DAH >= 99.5% clean, >= 95% occluded, no wrong payload, ahead of every other marker): " + verdict +
           " (" + detail + ")";
}

int runTable1(const Table1Args& a) {
    keepFreedMemoryForReuse(); // a batch of rendered frames (core/common/heap.hpp)
    auto size = parseLengthMm(a.size);
    if (!size) {
        printError(size.error().message);
        return kExitUsage;
    }
    eval::Table1Options o;
    o.spec.seed = a.seed;
    o.spec.views = a.views;
    o.spec.occluded = a.occluded;
    o.spec.occluders = a.occluders;
    o.spec.size_mm = *size;
    o.spec.min_distance_mm = a.min_distance;
    o.spec.max_distance_mm = a.max_distance;
    o.spec.max_tilt_deg = a.max_tilt;
    o.spec.camera.visible = a.visible_camera;
    o.spec.camera.room_light = !a.lights_off;
    if (auto st = eval::validate(o.spec); !st) {
        printError(st.error().message);
        return kExitUsage;
    }
    o.dataset_dir = a.dataset;
    o.save_images = !a.no_save;
    std::error_code ec;
    if (a.regenerate && fs::exists(o.dataset_dir / eval::kDatasetFile, ec)) {
        fs::remove(o.dataset_dir / eval::kDatasetFile, ec);
        if (ec) {
            printError("cannot remove " + (o.dataset_dir / eval::kDatasetFile).string() + ": " + ec.message());
            return kExitFailure;
        }
    }
    const bool reusing = o.save_images && fs::exists(o.dataset_dir / eval::kDatasetFile, ec);
    ProgressBar bar(reusing ? "reading" : "rendering and reading", !a.quiet);
    o.progress = [&bar](std::size_t done, std::size_t total) { bar.update(done, total); };
    auto run = eval::runTable1(o);
    if (!run) {
        printError(run.error().message);
        return run.error().code == Error::Code::InvalidArgument ? kExitUsage : kExitFailure;
    }
    const fs::path out(a.out_dir);
    fs::create_directories(out, ec);
    if (ec) {
        printError("cannot create " + a.out_dir + ": " + ec.message());
        return kExitFailure;
    }
    const std::string md = eval::table1Markdown(run->rows);
    Status st = writeText(out / "table1.md", md);
    if (st) st = writeText(out / "table1.csv", eval::table1Csv(run->rows));
    if (st) st = writeText(out / "samples.csv", eval::samplesCsv(run->samples));
    if (st) {
        st = writeText(out / "rate_vs_distance.svg",
                       eval::rateVsDistanceSvg(run->samples, o.spec.min_distance_mm, o.spec.max_distance_mm));
    }
    if (st) st = writeText(out / "rate_vs_angle.svg", eval::rateVsAngleSvg(run->samples, o.spec.max_tilt_deg));
    if (!st) {
        printError(st.error().message);
        return kExitFailure;
    }
    std::cout << "Table 1: " << run->views.size() << " images (" << (run->reused ? "reused from " : "")
              << (o.save_images ? a.dataset : std::string("in memory")) << "), " << o.spec.views
              << " clean views per background and marker, " << o.spec.occluded << " occluded per marker, "
              << (a.visible_camera ? "visible-light camera" : "infrared camera") << ", room light "
              << (a.lights_off ? "off" : "on") << "\n\n"
              << md << "\n"
              << goalLine(run->rows) << "\n"
              << "written: " << (out / "table1.md").string() << ", table1.csv, samples.csv, rate_vs_distance.svg, "
              << "rate_vs_angle.svg\n";
    return kExitOk;
}

void addTable1(CLI::App& eval, int& exit_code) {
    auto a = std::make_shared<Table1Args>();
    auto* cmd = eval.add_subcommand("table1", "The paper's Table 1 on a synthetic dataset: detection rate and time "
                                              "of the DAH pattern, ArUco, Data Matrix and Data Matrix with box, "
                                              "clean and occluded");
    cmd->footer("The dataset folder gets every image as PNG with its ground truth as JSON, and dataset.json; a later "
                "run with the same settings reads the images from it instead of rendering them. Results: "
                "table1.md, table1.csv, samples.csv (one line per reading), rate_vs_distance.svg and "
                "rate_vs_angle.svg in --out-dir. See docs/evaluation.md.");
    cmd->add_option("--dataset", a->dataset, "dataset folder (created, or reused when its settings match)")
        ->capture_default_str();
    cmd->add_option("--out-dir", a->out_dir, "where the tables and plots go")->capture_default_str();
    cmd->add_option("--views", a->views, "clean views per background and marker")
        ->check(CLI::Range(1, 100000))
        ->capture_default_str();
    cmd->add_option("--occluded", a->occluded, "occluded images per marker")
        ->check(CLI::Range(0, 1000000))
        ->capture_default_str();
    cmd->add_option("--occluders", a->occluders, "random circles per occluded image")
        ->check(CLI::Range(0, 100))
        ->capture_default_str();
    cmd->add_option("--seed", a->seed, "the dataset's seed")->capture_default_str();
    cmd->add_option("--size", a->size, "outer side of every marker")->capture_default_str();
    cmd->add_option("--min-distance", a->min_distance, "nearest camera distance, mm")
        ->check(CLI::Range(1.0, 1e5))
        ->capture_default_str();
    cmd->add_option("--max-distance", a->max_distance, "farthest camera distance, mm")
        ->check(CLI::Range(1.0, 1e5))
        ->capture_default_str();
    cmd->add_option("--max-tilt", a->max_tilt, "largest viewing angle, degrees")
        ->check(CLI::Range(0.0, 80.0))
        ->capture_default_str();
    cmd->add_flag("--visible-camera", a->visible_camera,
                  "a visible-light camera (IR-cut filter) instead of the infrared camera with its fill light");
    cmd->add_flag("--lights-off", a->lights_off, "the room's lights off");
    cmd->add_flag("--no-save", a->no_save, "render in memory; write no dataset");
    cmd->add_flag("--regenerate", a->regenerate, "render the dataset again even where the folder holds one");
    cmd->add_flag("--quiet", a->quiet, "no progress bar");
    cmd->callback([a, &exit_code] { exit_code = runTable1(*a); });
}

struct DockingArgs {
    std::string out_dir = "eval-results";
    int trials = 500;
    std::vector<double> rates{15, 30, 60};
    std::vector<std::string> lights{"on", "off"};
    std::uint32_t seed = 2023;
    int jobs = 0;
    bool visible_camera = false;
    int trace = -1;
    bool resume = false;
    bool resume_any_build = false;
    bool quiet = false;
};

std::string mm(double v, int decimals = 2) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
    return buf;
}

std::string caseName(const eval::DockingCase& c) {
    return mm(c.rate_hz, 0) + " Hz, light " + (c.room_light ? "on" : "off");
}

// CRC-32 of this program's own file: a saved case is reused by the build that produced it only.
std::optional<std::uint32_t> programCrc32() {
    std::ifstream in("/proc/self/exe", std::ios::binary);
    if (!in) return std::nullopt;
    uLong crc = crc32(0L, Z_NULL, 0);
    std::vector<char> buf(std::size_t{1} << 20);
    while (in.read(buf.data(), static_cast<std::streamsize>(buf.size())) || in.gcount() > 0)
        crc = crc32(crc, reinterpret_cast<const Bytef*>(buf.data()), static_cast<uInt>(in.gcount()));
    if (in.bad()) return std::nullopt;
    return static_cast<std::uint32_t>(crc);
}

// One case's trials: with --resume, those `saved` by an earlier run of this build (any build with
// --resume-any-build) with the same settings; otherwise, or where the saved file does not fit,
// run now and saved for a later --resume. Errors are printed.
std::optional<std::vector<eval::DockingTrial>> caseTrials(const eval::DockingSpec& spec, const eval::DockingCase& c,
                                                          const DockingArgs& a, const fs::path& saved,
                                                          std::optional<std::uint32_t> program) {
    const std::string key = eval::caseKey(spec, c);
    std::error_code ec;
    if ((a.resume || a.resume_any_build) && a.trace < 0 && fs::exists(saved, ec)) {
        auto text = readTextFile(saved.string());
        auto got = text ? eval::parseCaseTrials(*text, key, spec.trials) : Expected<eval::SavedCase>(text.error());
        char crc[16];
        std::snprintf(crc, sizeof crc, "%08x", got ? got->program_crc32 : 0U);
        if (got && (a.resume_any_build || got->program_crc32 == program)) {
            if (!a.quiet) {
                std::cerr << "docking " << caseName(c) << ": reused from " << saved.string()
                          << (got->program_crc32 == program ? ""
                                                            : std::string(" (saved by another build, ") + crc + ")")
                          << "\n";
            }
            return got->trials;
        }
        printWarning(saved.string() + ": " +
                     (got ? std::string("saved by another build (") + crc + ")" : got.error().message) +
                     "; running the case again");
    }
    ProgressBar bar("docking " + caseName(c), !a.quiet);
    auto trials = eval::runDocking(spec, c, [&bar](std::size_t d, std::size_t t) { bar.update(d, t); });
    if (!trials) {
        printError(trials.error().message);
        return std::nullopt;
    }
    if (program) {
        fs::create_directories(saved.parent_path(), ec);
        if (auto st = writeText(saved, eval::caseTrialsText(key, *program, *trials)); !st)
            printWarning(st.error().message + " (the case is not saved for --resume)");
    }
    return *trials;
}

// Every frame of a traced trial (--trace): the robot's true pose in the docked frame, what the
// reader said, and the docked pose in the base frame as seen and as it was.
std::string traceCsv(const eval::DockingTrial& t) {
    std::ostringstream csv;
    csv << "t_s,true_x_mm,true_y_mm,true_theta_deg,read,valid,read_by,status,points,rms_px,sd_x_mm,sd_y_mm,sd_z_mm,"
           "sd_rx_deg,sd_ry_deg,sd_rz_deg,ambiguous,seed,dock_sd_x_mm,dock_sd_y_mm,dock_sd_theta_deg,seen_x_mm,seen_y_"
           "mm,seen_theta_deg,true_target_x_mm,"
           "true_target_y_mm,true_target_theta_deg\n";
    for (const auto& f : t.trace) {
        const auto& e = f.pose;
        csv << f.t_s << "," << f.truth.x << "," << f.truth.y << "," << f.truth.theta_deg << "," << (f.read ? 1 : 0)
            << "," << (f.valid ? 1 : 0) << "," << detect::readByName(f.read_by) << "," << pose::statusName(e.status)
            << "," << e.points << "," << e.rms_px;
        for (int i = 0; i < 3; ++i)
            csv << "," << e.translation_sd[i];
        for (int i = 0; i < 3; ++i)
            csv << "," << e.rotation_sd_deg[i];
        csv << "," << (e.ambiguous ? 1 : 0) << "," << pose::seedName(e.seed) << "," << f.docking_sd.x << ","
            << f.docking_sd.y << "," << f.docking_sd.theta_deg << "," << f.target_seen.x << "," << f.target_seen.y
            << "," << f.target_seen.theta_deg << "," << f.target_true.x << "," << f.target_true.y << ","
            << f.target_true.theta_deg << "\n";
    }
    return csv.str();
}

int runDockingCmd(const DockingArgs& a) {
    keepFreedMemoryForReuse();
    eval::DockingSpec spec;
    spec.trials = a.trials;
    spec.seed = a.seed;
    spec.workers = a.jobs;
    spec.camera.visible = a.visible_camera;
    spec.trace_trial = a.trace;
    if (a.trace >= a.trials) {
        printError("--trace " + std::to_string(a.trace) + " is not a trial of " + std::to_string(a.trials));
        return kExitUsage;
    }
    if (auto st = eval::validate(spec); !st) {
        printError(st.error().message);
        return kExitUsage;
    }
    std::vector<eval::DockingCase> cases;
    for (const auto& l : a.lights) {
        if (l != "on" && l != "off") {
            printError("--lights takes on and off, not '" + l + "'");
            return kExitUsage;
        }
        for (const double r : a.rates)
            cases.push_back({r, l == "on"});
    }
    const fs::path out(a.out_dir);
    std::error_code ec;
    fs::create_directories(out, ec);
    if (ec) {
        printError("cannot create " + a.out_dir + ": " + ec.message());
        return kExitFailure;
    }
    std::ostringstream md, csv;
    md << "| case | trials | docked | frames read | x range nav / dock, mm | improvement | y range nav / dock, mm | "
          "improvement | theta range nav / dock, deg | improvement |\n|---|---|---|---|---|---|---|---|---|---|\n";
    csv << "case,rate_hz,light,trial,nav_x_mm,nav_y_mm,nav_theta_deg,dock_x_mm,dock_y_mm,dock_theta_deg,frames,read,"
           "time_s,docked\n";
    std::vector<eval::ValueGroup> box_x, box_y, box_t;
    const std::optional<std::uint32_t> program = programCrc32();
    if (!program) printWarning("cannot read this program's own file: finished cases are not saved for --resume");
    // Navigation alone is red (#d62728) in every plot: no case takes its colour.
    const std::vector<std::string> colours{"#1f77b4", "#2ca02c", "#ff7f0e", "#17becf", "#9467bd", "#8c564b"};
    for (std::size_t k = 0; k < cases.size(); ++k) {
        const auto& c = cases[k];
        const std::string stem = mm(c.rate_hz, 0) + "hz_light_" + (c.room_light ? "on" : "off");
        const auto trials = caseTrials(spec, c, a, out / "cases" / (stem + ".txt"), program);
        if (!trials) return kExitUsage;
        if (a.trace >= 0) {
            const fs::path trace = out / ("docking_trace_" + stem + ".csv");
            if (auto st = writeText(trace, traceCsv((*trials)[static_cast<std::size_t>(a.trace)])); !st) {
                printError(st.error().message);
                return kExitFailure;
            }
        }
        const eval::DockingSummary s = eval::summarise(*trials);
        const auto pct = [](double v) { return mm(v * 100, 1) + "%"; };
        md << "| " << caseName(c) << " | " << s.trials << " | " << s.docked << " | " << pct(s.read_share) << " | "
           << mm(s.x.nav_range) << " / " << mm(s.x.dock_range) << " | " << pct(s.x.improvement) << " | "
           << mm(s.y.nav_range) << " / " << mm(s.y.dock_range) << " | " << pct(s.y.improvement) << " | "
           << mm(s.theta.nav_range, 3) << " / " << mm(s.theta.dock_range, 3) << " | " << pct(s.theta.improvement)
           << " |\n";
        eval::PointGroup nav{"navigation alone", "#d62728", {}}, dock{"docking on FiMa-Reader", "#1f77b4", {}};
        const std::string& colour = colours[k % colours.size()];
        eval::ValueGroup gx{caseName(c), colour, {}}, gy{caseName(c), colour, {}}, gt{caseName(c), colour, {}};
        if (k == 0) {
            eval::ValueGroup nx{"navigation alone", "#d62728", {}}, ny = nx, nt = nx;
            for (const auto& t : *trials) {
                nx.values.push_back(t.nav_error.x);
                ny.values.push_back(t.nav_error.y);
                nt.values.push_back(t.nav_error.theta_deg);
            }
            box_x.push_back(nx);
            box_y.push_back(ny);
            box_t.push_back(nt);
        }
        for (std::size_t i = 0; i < trials->size(); ++i) {
            const auto& t = (*trials)[i];
            nav.points.emplace_back(t.nav_error.x, t.nav_error.y);
            dock.points.emplace_back(t.dock_error.x, t.dock_error.y);
            gx.values.push_back(t.dock_error.x);
            gy.values.push_back(t.dock_error.y);
            gt.values.push_back(t.dock_error.theta_deg);
            csv << "\"" << caseName(c) << "\"," << c.rate_hz << "," << (c.room_light ? "on" : "off") << "," << i << ","
                << t.nav_error.x << "," << t.nav_error.y << "," << t.nav_error.theta_deg << "," << t.dock_error.x << ","
                << t.dock_error.y << "," << t.dock_error.theta_deg << "," << t.frames << "," << t.read << ","
                << t.time_s << "," << (t.docked ? 1 : 0) << "\n";
        }
        box_x.push_back(gx);
        box_y.push_back(gy);
        box_t.push_back(gt);
        if (auto st = writeText(
                out / ("docking_scatter_" + stem + ".svg"),
                eval::scatterSvg("Final position error, " + caseName(c), "x error, mm", "y error, mm", {nav, dock}));
            !st) {
            printError(st.error().message);
            return kExitFailure;
        }
    }
    md << "\nThe paper's improvements (Experiment 2): x " << mm(eval::kPaperImprovementX * 100, 2) << "%, y "
       << mm(eval::kPaperImprovementY * 100, 1) << "%, theta " << mm(eval::kPaperImprovementTheta * 100, 2) << "%.\n";
    Status st = writeText(out / "docking.md", md.str());
    if (st) st = writeText(out / "docking.csv", csv.str());
    if (st) st = writeText(out / "docking_box_x.svg", eval::boxPlotSvg("Final x error", "mm", box_x));
    if (st) st = writeText(out / "docking_box_y.svg", eval::boxPlotSvg("Final y error", "mm", box_y));
    if (st) st = writeText(out / "docking_box_theta.svg", eval::boxPlotSvg("Final heading error", "degrees", box_t));
    if (!st) {
        printError(st.error().message);
        return kExitFailure;
    }
    std::cout << "Docking: " << a.trials << " trials per case, " << (a.visible_camera ? "visible-light" : "infrared")
              << " camera\n\n"
              << md.str() << "written: " << (out / "docking.md").string()
              << ", docking.csv, docking_box_{x,y,theta}.svg, docking_scatter_*.svg\n";
    return kExitOk;
}

void addDocking(CLI::App& eval, int& exit_code) {
    auto a = std::make_shared<DockingArgs>();
    auto* cmd = eval.add_subcommand("docking", "The paper's Experiments 2-4 in simulation: final docking error of "
                                               "an AMR on navigation alone and with docking on FiMa-Reader poses");
    cmd->footer("Every frame is rendered from the robot's true pose and read by the real detector and pose "
                "estimator. Results: docking.md, docking.csv (every trial), box plots and scatter plots in "
                "--out-dir. See docs/evaluation.md.");
    cmd->add_option("--out-dir", a->out_dir, "where the tables and plots go")->capture_default_str();
    cmd->add_option("--trials", a->trials, "trials per case")->check(CLI::Range(1, 1000000))->capture_default_str();
    cmd->add_option("--rates", a->rates, "camera rates, Hz")->check(CLI::Range(1.0, 1000.0))->delimiter(',');
    cmd->add_option("--lights", a->lights, "room light cases: on, off")->delimiter(',');
    cmd->add_option("--seed", a->seed, "the trials' seed")->capture_default_str();
    cmd->add_option("--jobs", a->jobs, "threads running trials (0: one per core; the results do not depend on it)")
        ->check(CLI::Range(0, 256))
        ->capture_default_str();
    cmd->add_flag("--visible-camera", a->visible_camera, "a visible-light camera instead of the infrared one");
    cmd->add_option("--trace", a->trace,
                    "write every frame of trial N of each case to docking_trace_<case>.csv (the case is run, not "
                    "resumed)")
        ->check(CLI::Range(0, 1000000));
    cmd->add_flag("--resume", a->resume,
                  "reuse the cases that an earlier run of this same build with the same settings finished "
                  "(--out-dir/cases/)");
    cmd->add_flag("--resume-any-build", a->resume_any_build,
                  "as --resume, also reusing cases another build saved (to redraw the tables and plots after a "
                  "change that cannot alter the trials)");
    cmd->add_flag("--quiet", a->quiet, "no progress bar");
    cmd->callback([a, &exit_code] { exit_code = runDockingCmd(*a); });
}

struct PoseArgs {
    std::string out_dir = "eval-results";
    eval::PoseValiditySpec spec;
    std::vector<std::string> lightings;
    std::string rule = "reader";
};

int runPoseCmd(const PoseArgs& a) {
    eval::PoseValiditySpec spec = a.spec;
    if (!a.lightings.empty()) {
        spec.lightings.clear();
        for (const auto& key : a.lightings) {
            const auto l = eval::lightingFromKey(key);
            if (!l) {
                printError("unknown lighting '" + key +
                           "' (infrared, visible-lights-off, fill-light-weak, fill-light-failed, low-contrast, "
                           "heavy-noise)");
                return kExitUsage;
            }
            spec.lightings.push_back(*l);
        }
    }
    if (a.rule == "off") spec.poser = eval::ruleOff();
    if (auto st = eval::validate(spec); !st) {
        printError(st.error().message);
        return kExitUsage;
    }
    auto run = eval::runPoseValidity(spec);
    if (!run) {
        printError(run.error().message);
        return kExitFailure;
    }
    const fs::path out = a.out_dir;
    std::error_code ec;
    fs::create_directories(out, ec);
    const std::string md = eval::poseValidityMarkdown(run->rows, spec);
    Status st = writeText(out / "pose-validity.md", md);
    if (st) st = writeText(out / "pose-validity.csv", eval::poseSamplesCsv(run->samples));
    if (!st) {
        printError(st.error().message);
        return kExitFailure;
    }
    std::cout << "Pose validity: " << spec.sequences << " approaches of " << spec.frames_per_sequence << " frames and "
              << spec.single_views << " single views per lighting\n\n"
              << md << "written: " << (out / "pose-validity.md").string() << ", pose-validity.csv (every frame)\n";
    int wrong = 0;
    for (const auto& r : run->rows)
        wrong += r.wrong;
    return wrong == 0 ? kExitOk : kExitFailure;
}

void addPose(CLI::App& eval, int& exit_code) {
    auto a = std::make_shared<PoseArgs>();
    auto* cmd = eval.add_subcommand("pose", "Is a pose reported valid ever wrong? Dark, noisy and worn views, "
                                            "posed as the server poses them, against the truth");
    cmd->footer("Docking approaches (250 -> 100 mm) and single views under each lighting, read with every read "
                "path and a registry, posed with the server's pose stage. Exit 1 when a valid pose is off by more "
                "than --max-error-mm or --max-error-deg. Results: pose-validity.md, pose-validity.csv (every "
                "frame) in --out-dir. See docs/pose.md.");
    cmd->add_option("--out-dir", a->out_dir, "where the table and the samples go")->capture_default_str();
    cmd->add_option("--lightings", a->lightings,
                    "infrared, visible-lights-off, fill-light-weak, fill-light-failed, low-contrast, heavy-noise "
                    "(default: all)")
        ->delimiter(',');
    cmd->add_option("--sequences", a->spec.sequences, "approaches per lighting")
        ->check(CLI::Range(0, 10000))
        ->capture_default_str();
    cmd->add_option("--frames", a->spec.frames_per_sequence, "frames per approach")
        ->check(CLI::Range(1, 100000))
        ->capture_default_str();
    cmd->add_option("--views", a->spec.single_views, "single views per lighting")
        ->check(CLI::Range(0, 1000000))
        ->capture_default_str();
    cmd->add_option("--max-error-mm", a->spec.max_error_mm, "a valid pose further off is wrong")->capture_default_str();
    cmd->add_option("--max-error-deg", a->spec.max_error_deg, "likewise, degrees")->capture_default_str();
    cmd->add_option("--seed", a->spec.seed, "the views' seed")->capture_default_str();
    cmd->add_option("--rule", a->rule,
                    "reader: the reader's validity rule (its defaults); off: a pose is valid when its corners fit "
                    "(RMS within 3 px), as before the rule, for comparison")
        ->check(CLI::IsMember({"reader", "off"}))
        ->capture_default_str();
    cmd->add_option("--jobs", a->spec.workers, "threads (0: one per core; the results do not depend on it)")
        ->check(CLI::Range(0, 256))
        ->capture_default_str();
    cmd->callback([a, &exit_code] { exit_code = runPoseCmd(*a); });
}

} // namespace

void addEvalCommand(CLI::App& app, int& exit_code) {
    auto* eval = app.add_subcommand("eval", "The paper's experiments reproduced on synthetic data "
                                            "(docs/evaluation.md)");
    eval->require_subcommand(1);
    addTable1(*eval, exit_code);
    addDocking(*eval, exit_code);
    addPose(*eval, exit_code);
}

} // namespace fima::app
