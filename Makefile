# FiMa-Reader: the two commands of the README's quick start, and the rest of the developer loop.
#   make run    install the Debian packages, build, run the embedded default job
#   make test   install the Debian packages, build, run every test
# What runs where in CI, and why, with the measured times: docs/ci.md.
BUILD      ?= build
SAN_BUILD  ?= build-san
TSAN_BUILD ?= build-tsan
FUZZ_SECONDS ?= 30
JOBS       ?= $(shell nproc)
CMAKE_ARGS ?=
# A new build tree is made for Ninja (packaging/install-deps.sh installs it); one that exists keeps
# the generator it was made with.
generator = $(if $(wildcard $(1)/CMakeCache.txt),,-G Ninja)

.PHONY: all deps build run test san-build test-asan tsan-build test-tsan soak fuzz bench eval package package-arm64 format format-check tidy tidy-ci clean

all: build

deps:
	packaging/install-deps.sh

# The benchmarks are configured but left out of this build (bench/ is EXCLUDE_FROM_ALL): `make bench`
# builds them.
build: deps
	cmake -S . -B $(BUILD) $(call generator,$(BUILD)) -DCMAKE_BUILD_TYPE=RelWithDebInfo $(CMAKE_ARGS)
	cmake --build $(BUILD) -j$(JOBS)

# The embedded default: the reader appliance on its simulated IR camera (a DAH docking approach at
# 60 fps), Modbus TCP on 127.0.0.1:1502, the result stream on 127.0.0.1:5020; Ctrl-C stops it.
# Watch it with `build/app/fima client 127.0.0.1` or `mbpoll -t 3 -0 -r 0 -c 40 -p 1502 127.0.0.1`.
run: build
	$(BUILD)/app/fima serve --db $(BUILD)/fima.db

test: build
	ctest --test-dir $(BUILD) --output-on-failure -j$(JOBS) --no-tests=error

# Soak (docs/reliability.md): `fima serve` on the simulated camera at 60 fps for SOAK_DURATION under
# 16 stream subscribers, a slow one, 8 Modbus pollers and 4 chromium live views; memory, file
# descriptors, drops, the log and a clean SIGTERM checked; the report table in $(BUILD)/soak-report.md.
SOAK_DURATION ?= 10m
soak: build
	tests/soak/run --duration $(SOAK_DURATION) --fima $(BUILD)/app/fima --node-dir $(BUILD)/tests/web-e2e \
	  --report $(BUILD)/soak-report.md

# The Debian package (docs/deploy.md): $(BUILD)/packages/fima-reader_<version>_<arch>.deb.
package: build
	cd $(BUILD) && cpack
	@ls -l $(BUILD)/packages/*.deb

# The arm64 package for the appliance board, cross-built in a Debian 12 chroot with the :arm64
# libraries, its unit tests run under qemu-user-static (packaging/cross-arm64.sh, docs/deploy.md
# §7; heavy: not part of `make test` or CI).
package-arm64:
	packaging/cross-arm64.sh

# The detector against OpenCV, libapriltag and ZXing on the same frames (ratios), the pose against
# a single ArUco, the pipeline's throughput and latency, the service's capture-to-client latency,
# the read paths' detection rates (with and without a registry), dm mode against stock ZXing on
# hard photos, and what a simulated frame costs beside its detection (see bench/).
bench: build
	cmake --build $(BUILD) -j$(JOBS) --target fima_benchmarks
	$(BUILD)/bench/fima_bench
	$(BUILD)/bench/fima_render_bench
	$(BUILD)/bench/fima_pose_bench
	$(BUILD)/bench/fima_pipeline_bench
	$(BUILD)/bench/fima_server_bench
	$(BUILD)/bench/fima_read_paths_eval
	$(BUILD)/bench/fima_registryless_eval
	$(BUILD)/bench/fima_dm_photos_eval
	$(BUILD)/bench/fima_sequence_eval

# The paper's experiments on synthetic data (docs/evaluation.md): Table 1 on the default dataset
# (4 markers x 4 backgrounds x 25 views, 1000 occluded images per marker; the dataset is kept in
# $(BUILD)/eval-dataset and reused), then the docking experiments (500 trials per case, about 80
# minutes on two cores; each finished case is kept and --resume goes on from there after an
# interruption; EVAL_DOCKING_ARGS=--trials 20 for a quick look). Not part of `make test`.
EVAL_TABLE1_ARGS ?=
EVAL_DOCKING_ARGS ?=
eval: build
	$(BUILD)/app/fima eval table1 --dataset $(BUILD)/eval-dataset --out-dir $(BUILD)/eval-results $(EVAL_TABLE1_ARGS)
	$(BUILD)/app/fima eval docking --out-dir $(BUILD)/eval-results --resume $(EVAL_DOCKING_ARGS)

# One clang build carries AddressSanitizer + UndefinedBehaviorSanitizer and the libFuzzer targets:
# the libraries are instrumented for both (-fsanitize=fuzzer-no-link,address,undefined), the fuzz
# mains linked with -fsanitize=fuzzer (tests/fuzz/CMakeLists.txt). It defines the unit tests, the
# black-box tests of the program and one end-to-end smoke (tests/CMakeLists.txt).
san-build: deps
	cmake -S . -B $(SAN_BUILD) $(call generator,$(SAN_BUILD)) -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
	  -DCMAKE_BUILD_TYPE=None -DFIMA_SANITIZE=ON -DFIMA_BUILD_FUZZ=ON -DFIMA_BUILD_BENCH=OFF -DFIMA_UNITY_BUILD=ON \
	  $(CMAKE_ARGS)
	cmake --build $(SAN_BUILD) -j$(JOBS)

# Its tests, but for the detector's statistical sweeps (120 rendered scenes each, minutes under
# ASan): their code paths run under ASan in the detector's own tests, the occlusion and read-path
# tests and the fuzzed image path; `make test` runs the sweeps. Likewise the pose evaluation's two
# rendered runs (385 frames): the pose stage and the rule run under ASan in test_pose_validity.
# ASAN_EXCLUDE= runs everything.
ASAN_EXCLUDE ?= ^(DetectorScenes[.](CleanFrames|HarshFrames|OccludedFrames|BoxedAndBare|SingleAruco)|PoseValidity[.](NoValidPoseIsWrongUnderTheReadersRule|WithTheRuleOffTheDarkViewsGiveWrongValidPoses))
test-asan: san-build
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 LSAN_OPTIONS=suppressions=$(CURDIR)/tests/lsan.supp:print_suppressions=0 \
	  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  ctest --test-dir $(SAN_BUILD) --output-on-failure -j$(JOBS) --no-tests=error $(if $(ASAN_EXCLUDE),-E '$(ASAN_EXCLUDE)')

# The libFuzzer targets of tests/fuzz (tests/fuzz/README.md), from the same build: each runs
# FUZZ_SECONDS from a scratch copy of its checked-in corpus, $(JOBS) at a time; fails on any crash,
# leak, timeout or memory blow-up, and prints each target's executions and coverage.
fuzz: san-build
	tests/fuzz/run.sh --jobs $(JOBS) $(SAN_BUILD)/tests/fuzz $(FUZZ_SECONDS)

# ThreadSanitizer (clang) over the tests of the parts that run threads: the program's libraries and
# the test programs marked CONCURRENT in tests/CMakeLists.txt (pipeline, listeners, store, web, ...).
tsan-build: deps
	cmake -S . -B $(TSAN_BUILD) $(call generator,$(TSAN_BUILD)) -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
	  -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFIMA_TSAN=ON -DFIMA_BUILD_BENCH=OFF -DFIMA_UNITY_BUILD=ON $(CMAKE_ARGS)
	cmake --build $(TSAN_BUILD) -j$(JOBS) --target fima_tsan_tests

test-tsan: tsan-build
	TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1:suppressions=$(CURDIR)/tests/tsan.supp \
	  ctest --test-dir $(TSAN_BUILD) --output-on-failure -j$(JOBS) --no-tests=error

SOURCES = $(shell git ls-files '*.cpp' '*.hpp')

format:
	clang-format -i $(SOURCES)

format-check:
	@clang-format --dry-run --Werror $(SOURCES) && echo "format-check: $(words $(SOURCES)) files as .clang-format has them"

# tidy: every .cpp file with every check of .clang-tidy, $(JOBS) clang-tidy processes at a time, a
# file each (so the last files spread over every core; xargs exits non-zero if any reports one).
# tidy-ci, CI's step: the program's sources, the fuzz targets and the test support (TIDY_CI; the
# test cases are left to `make tidy`), the clang static analyzer's checks only on the code that
# takes outside input (TIDY_CI_ANALYZED: the listeners, the store, the camera, the protocol, image
# and text decoding, the fuzz targets). With TIDY_BASE=REV, only the files whose result the change
# since REV can have altered (.ci/tidy-scope, which reads these two lists; docs/ci.md).
TIDY_CI = $(filter-out tests/%,$(filter %.cpp,$(SOURCES))) $(filter tests/fuzz/%.cpp tests/support/%.cpp,$(SOURCES))
TIDY_CI_ANALYZED = $(filter server/% protocol/% web/% core/common/% tests/fuzz/%,$(TIDY_CI))
TIDY_BASE ?=
tidy: build
	printf '%s\n' $(filter %.cpp,$(SOURCES)) | xargs -P $(JOBS) -n 1 clang-tidy -p $(BUILD) --quiet

tidy-ci: build
	.ci/tidy-scope --build $(BUILD) $(if $(TIDY_BASE),--base $(TIDY_BASE)) > $(BUILD)/tidy-scope.txt
	xargs -r -P $(JOBS) -L 1 sh -c 'if [ "$$0" = A ]; then exec clang-tidy -p $(BUILD) --quiet "$$1"; \
	  else exec clang-tidy -p $(BUILD) --quiet "--checks=-clang-analyzer-*" "$$1"; fi' < $(BUILD)/tidy-scope.txt

clean:
	rm -rf $(BUILD) $(SAN_BUILD) $(TSAN_BUILD)
