# FiMa-Reader: the two commands of the README's quick start, and the rest of the developer loop.
#   make run    install the Debian packages, build, run the embedded default job
#   make test   install the Debian packages, build, run every test
BUILD      ?= build
ASAN_BUILD ?= build-asan
TSAN_BUILD ?= build-tsan
FUZZ_BUILD ?= build-fuzz
FUZZ_SECONDS ?= 30
JOBS       ?= $(shell nproc)
CMAKE_ARGS ?=

.PHONY: all deps build run test test-asan test-tsan soak fuzz bench eval package package-arm64 format format-check tidy tidy-ci clean

all: build

deps:
	packaging/install-deps.sh

build: deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=RelWithDebInfo $(CMAKE_ARGS)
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
# the read paths' detection rates, and what a simulated frame costs beside its detection (see bench/).
bench: build
	$(BUILD)/bench/fima_bench
	$(BUILD)/bench/fima_render_bench
	$(BUILD)/bench/fima_pose_bench
	$(BUILD)/bench/fima_pipeline_bench
	$(BUILD)/bench/fima_server_bench
	$(BUILD)/bench/fima_read_paths_eval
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

# Unit tests under AddressSanitizer + UndefinedBehaviorSanitizer, but for the detector's statistical
# sweeps (120 rendered scenes each, 4 minutes of the run under ASan): the same code paths run
# under ASan in the detector's own tests, the occlusion and read-path tests and the fuzzed image
# path; `make test` runs the sweeps. ASAN_EXCLUDE= runs everything.
ASAN_EXCLUDE ?= ^DetectorScenes[.](CleanFrames|HarshFrames|OccludedFrames|BoxedAndBare|SingleAruco)
test-asan: deps
	cmake -S . -B $(ASAN_BUILD) -DCMAKE_BUILD_TYPE=Debug -DFIMA_SANITIZE=ON -DFIMA_BUILD_BENCH=OFF $(CMAKE_ARGS)
	cmake --build $(ASAN_BUILD) -j$(JOBS)
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 LSAN_OPTIONS=suppressions=$(CURDIR)/tests/lsan.supp:print_suppressions=0 \
	  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  ctest --test-dir $(ASAN_BUILD) --output-on-failure -j$(JOBS) --no-tests=error $(if $(ASAN_EXCLUDE),-E '$(ASAN_EXCLUDE)')

# The server's tests (threads: pipeline, result bus, listeners, store, web) under ThreadSanitizer.
test-tsan: deps
	cmake -S . -B $(TSAN_BUILD) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DFIMA_TSAN=ON -DFIMA_BUILD_BENCH=OFF $(CMAKE_ARGS)
	cmake --build $(TSAN_BUILD) -j$(JOBS) --target fima_server_tests
	TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1:suppressions=$(CURDIR)/tests/tsan.supp $(TSAN_BUILD)/tests/fima_server_tests

# The libFuzzer targets of tests/fuzz (clang, ASan+UBSan; tests/fuzz/README.md): built alone in
# $(FUZZ_BUILD), each run FUZZ_SECONDS from a scratch copy of its checked-in corpus; fails on any
# crash, leak, timeout or memory blow-up, and prints each target's executions and coverage.
fuzz: deps
	cmake -S . -B $(FUZZ_BUILD) -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=None \
	  "-DCMAKE_CXX_FLAGS=-O1 -gline-tables-only" -DFIMA_BUILD_FUZZ=ON -DFIMA_BUILD_TESTS=OFF -DFIMA_BUILD_BENCH=OFF \
	  -DFIMA_FUZZ_SECONDS=$(FUZZ_SECONDS) $(CMAKE_ARGS)
	cmake --build $(FUZZ_BUILD) -j$(JOBS) --target fuzz-targets
	cmake --build $(FUZZ_BUILD) --target fuzz-run

SOURCES = $(shell git ls-files '*.cpp' '*.hpp')

format:
	clang-format -i $(SOURCES)

format-check:
	clang-format --dry-run --Werror $(SOURCES)

# Every .cpp file, $(JOBS) clang-tidy processes at a time, a file each (so the last files spread over
# every core; xargs exits non-zero if any reports an error).
# tidy-ci, CI's step: the program's sources, the fuzz targets and the test support, without the
# test cases themselves (a third of the files and more of the time; `make tidy` covers them). The
# clang static analyzer's checks (half to two thirds of a file's time) run there on the code that
# takes outside input (the listeners, the store, the camera, the protocol, image and text
# decoding, the fuzz targets); the rest gets every other check in CI, and the analyzer too in
# `make tidy` (ASan, UBSan and TSan run all of it in CI).
TIDY_ALL = $(filter %.cpp,$(SOURCES))
TIDY_CI = $(filter-out tests/%,$(TIDY_ALL)) $(filter tests/fuzz/% tests/support/%,$(TIDY_ALL))
TIDY_CI_ANALYZED = $(filter server/% protocol/% web/% core/common/% tests/fuzz/%,$(TIDY_CI))
tidy: build
	printf '%s\n' $(TIDY_ALL) | xargs -P $(JOBS) -n 1 clang-tidy -p $(BUILD) --quiet

tidy-ci: build
	{ printf 'A %s\n' $(TIDY_CI_ANALYZED); printf 'C %s\n' $(filter-out $(TIDY_CI_ANALYZED),$(TIDY_CI)); } | \
	  xargs -P $(JOBS) -L 1 sh -c 'if [ "$$0" = A ]; then exec clang-tidy -p $(BUILD) --quiet "$$1"; \
	    else exec clang-tidy -p $(BUILD) --quiet "--checks=-clang-analyzer-*" "$$1"; fi'

clean:
	rm -rf $(BUILD) $(ASAN_BUILD) $(TSAN_BUILD) $(FUZZ_BUILD)
