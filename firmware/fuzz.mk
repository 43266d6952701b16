# Fuzzing the device's receive path (tests/fuzz_device.c) under AddressSanitizer and
# UndefinedBehaviorSanitizer; included by the Makefile, whose CC, BUILD, CORE_SRCS and
# CORE_HDRS it uses.
#
#   make fuzz-driver      build/fuzz_device: the own driver (tests/fuzz_main.c), any C compiler
#                         with the sanitizers (gcc or clang)
#   make fuzz             FUZZ_STREAMS (10^6) generated streams through it, from FUZZ_SEED
#   make fuzz-seeds       build/fuzz-seeds: the seed corpus, from docs/protocol_vectors.json
#   make fuzz-libfuzzer   build/fuzz_device_libfuzzer (clang's libFuzzer) run FUZZ_RUNS (10^6)
#                         inputs from the seeds, growing build/fuzz-corpus
#   make fuzz-coverage    line and branch coverage of the core (clang's source-based coverage):
#                         FUZZ_COVERAGE_STREAMS streams of the own driver and libFuzzer's corpus
#
# And the benchmark of the device's work per tick (benchmarks/bench_firmware.py), the core
# built as for the host build:
#
#   make bench-tick       build/bench_tick
#
# A finding stops the run with the sanitizer's report or the broken invariant, and the input:
# libFuzzer saves it as crash-*; the own driver prints it in hex (run a saved one with
# build/fuzz_device --run FILE).

FUZZ_SANITIZE := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
FUZZ_CFLAGS := -std=c99 -Wall -Wextra -Werror -O1 -g -Icore -Itests
FUZZ_SRCS := tests/fuzz_device.c $(CORE_SRCS) core/trms_bridge.c
FUZZ_HDRS := tests/fuzz_device.h $(CORE_HDRS)
FUZZ_STREAMS ?= 1000000
FUZZ_RUNS ?= 1000000
FUZZ_SEED ?= 1
FUZZ_COVERAGE_STREAMS ?= 100000
FUZZ_ENV := ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1
# clang (libFuzzer and the coverage): the first found, or CLANG=... on the command line.
CLANG ?= $(shell for c in clang clang-19 clang-18 clang-17 clang-16 clang-15 clang-14; do \
                   command -v $$c && break; done)
CLANG_VERSION = $(shell $(CLANG) -dumpversion 2>/dev/null | cut -d. -f1)
LLVM_PROFDATA ?= $(shell command -v llvm-profdata || command -v llvm-profdata-$(CLANG_VERSION))
LLVM_COV ?= $(shell command -v llvm-cov || command -v llvm-cov-$(CLANG_VERSION))
NEED_CLANG = @test -n "$(CLANG)" || { echo "fuzz.mk: no clang here (Debian: apt-get install \
clang libclang-rt-dev or clang-14 libclang-rt-14-dev); make fuzz needs only $(CC)"; exit 1; }

.PHONY: fuzz-driver fuzz fuzz-seeds fuzz-libfuzzer fuzz-coverage bench-tick

fuzz-driver: $(BUILD)/fuzz_device

$(BUILD)/fuzz_device: tests/fuzz_main.c $(FUZZ_SRCS) $(FUZZ_HDRS) fuzz.mk Makefile | $(BUILD)
	$(CC) $(FUZZ_CFLAGS) $(FUZZ_SANITIZE) -o $@ tests/fuzz_main.c $(FUZZ_SRCS)

fuzz: $(BUILD)/fuzz_device
	$(FUZZ_ENV) $(BUILD)/fuzz_device --streams $(FUZZ_STREAMS) --seed $(FUZZ_SEED)

fuzz-seeds: $(BUILD)/fuzz_device
	rm -rf $(BUILD)/fuzz-seeds
	mkdir -p $(BUILD)/fuzz-seeds
	$(FUZZ_ENV) $(BUILD)/fuzz_device --seeds $(BUILD)/fuzz-seeds ../docs/protocol_vectors.json

$(BUILD)/fuzz_device_libfuzzer: $(FUZZ_SRCS) $(FUZZ_HDRS) fuzz.mk Makefile | $(BUILD)
	$(NEED_CLANG)
	$(CLANG) $(FUZZ_CFLAGS) -fsanitize=fuzzer $(FUZZ_SANITIZE) -o $@ $(FUZZ_SRCS)

fuzz-libfuzzer: $(BUILD)/fuzz_device_libfuzzer fuzz-seeds
	mkdir -p $(BUILD)/fuzz-corpus
	$(FUZZ_ENV) $(BUILD)/fuzz_device_libfuzzer -runs=$(FUZZ_RUNS) -seed=$(FUZZ_SEED) \
	    -max_len=4096 -print_final_stats=1 -artifact_prefix=$(BUILD)/ \
	    $(BUILD)/fuzz-corpus $(BUILD)/fuzz-seeds

$(BUILD)/fuzz_device_coverage: tests/fuzz_main.c $(FUZZ_SRCS) $(FUZZ_HDRS) fuzz.mk Makefile | $(BUILD)
	$(NEED_CLANG)
	$(CLANG) $(FUZZ_CFLAGS) -fprofile-instr-generate -fcoverage-mapping -o $@ \
	    tests/fuzz_main.c $(FUZZ_SRCS)

fuzz-coverage: $(BUILD)/fuzz_device_coverage fuzz-seeds
	rm -f $(BUILD)/fuzz-*.profraw
	LLVM_PROFILE_FILE=$(BUILD)/fuzz-driver.profraw $(BUILD)/fuzz_device_coverage \
	    --streams $(FUZZ_COVERAGE_STREAMS) --seed $(FUZZ_SEED)
	LLVM_PROFILE_FILE=$(BUILD)/fuzz-corpus.profraw $(BUILD)/fuzz_device_coverage --run \
	    $(BUILD)/fuzz-seeds/* $(wildcard $(BUILD)/fuzz-corpus/*)
	$(LLVM_PROFDATA) merge -o $(BUILD)/fuzz.profdata $(BUILD)/fuzz-*.profraw
	$(LLVM_COV) report $(BUILD)/fuzz_device_coverage -instr-profile=$(BUILD)/fuzz.profdata \
	    core/trms_frame.c core/trms_msg.c core/trms_device.c core/trms_bridge.c

bench-tick: $(BUILD)/bench_tick

$(BUILD)/bench_tick: tests/bench_tick.c $(CORE_SRCS) $(CORE_HDRS) fuzz.mk Makefile | $(BUILD)
	$(CC) $(CFLAGS_STRICT) -Icore -o $@ tests/bench_tick.c $(CORE_SRCS)
