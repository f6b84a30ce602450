SHELL := /bin/bash
# Host builds of the firmware's portable core, and a size check for the M0+.
#   make test           unit tests against tests/vectors/protocol_v2.json
#   make virtual-board  the sketch's main loop on a PC, Serial on a pty
#   make target-check   the core built for the SAMD21 (Cortex-M0+), with sizes
#   make emulate        that M0+ code executed in Unicorn: the vectors' board rules (against the host
#                       build's outcomes), HMAC and pass times, stack depth, unaligned accesses: one JSON line
#   make fuzz           >= 10^6 fuzzed inputs through the decoder, the gate and the main loop,
#                       under ASan/UBSan: libFuzzer with clang++, else a seeded generator with g++
CXX ?= g++
ARM_CXX ?= arm-none-eabi-g++
ARM_SIZE ?= arm-none-eabi-size
ARM_OBJCOPY ?= arm-none-eabi-objcopy
ARM_NM ?= arm-none-eabi-nm
BUILD := build
CORE := hps_link/hps_protocol.cpp hps_link/hps_core.cpp hps_link/hps_sha256.cpp hps_link/hps_board.cpp \
	hps_link/hps_i2c.cpp hps_link/hps_nonce.cpp
HEADERS := $(wildcard hps_link/*.h) $(wildcard test/*.h)
WARN := -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion
# HPS_HOST_CLOCK: the host HALs' moving clock charges each SHA-256 block its M0+ time (test/host_clock.h).
# -g1: line tables, which is what an ASan or UBSan report prints (function, file, line); -g's variable locations
# are for a debugger (make DEBUG=-g), and cost test_core.cpp's compile 47 s of CPU against 25.
DEBUG ?= -g1
HOST_FLAGS := -std=c++11 -O1 $(DEBUG) $(WARN) -fsanitize=address,undefined -fno-omit-frame-pointer -DHPS_HOST_CLOCK
TEST_FLAGS := -std=c++17 -O1 $(DEBUG) -Wall -Wextra -Werror -fsanitize=address,undefined -fno-omit-frame-pointer
ARM_FLAGS := -mcpu=cortex-m0plus -mthumb -Os -fno-exceptions -fno-rtti -std=gnu++11 \
	-ffunction-sections -fdata-sections $(WARN)
VECTORS := ../tests/vectors/protocol_v2.json

CLANGXX ?= clang++
FUZZ_RUNS ?= 1000000
FUZZ_JOBS ?= 2
FUZZ_SAN := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
FUZZ_SRC := test/fuzz_board.cpp $(CORE)

.PHONY: test virtual-board target-check emulate fuzz clean
.DELETE_ON_ERROR:

test: $(BUILD)/test_core $(BUILD)/test_faults
	./$(BUILD)/test_core $(VECTORS)
	./$(BUILD)/test_faults

$(BUILD)/core-host/%.o: hps_link/%.cpp $(HEADERS)
	@mkdir -p $(dir $@)
	$(CXX) $(HOST_FLAGS) -c $< -o $@

HOST_OBJS := $(patsubst hps_link/%.cpp,$(BUILD)/core-host/%.o,$(CORE))

$(BUILD)/test_core: test/test_core.cpp test/host_clock.cpp $(HOST_OBJS) $(HEADERS)
	$(CXX) $(TEST_FLAGS) test/test_core.cpp test/host_clock.cpp $(HOST_OBJS) -o $@

$(BUILD)/test_faults: test/test_faults.cpp test/host_clock.cpp $(HOST_OBJS) $(HEADERS)
	$(CXX) $(TEST_FLAGS) test/test_faults.cpp test/host_clock.cpp $(HOST_OBJS) -o $@

virtual-board: $(BUILD)/virtual_board

$(BUILD)/virtual_board: test/virtual_board.cpp test/host_clock.cpp $(HOST_OBJS) $(HEADERS)
	$(CXX) $(TEST_FLAGS) test/virtual_board.cpp test/host_clock.cpp $(HOST_OBJS) -o $@ -lutil

$(BUILD)/core-arm/%.o: hps_link/%.cpp $(HEADERS)
	@mkdir -p $(dir $@)
	$(ARM_CXX) $(ARM_FLAGS) -c $< -o $@

ARM_OBJS := $(patsubst hps_link/%.cpp,$(BUILD)/core-arm/%.o,$(CORE))

# A whole image of the core (with test/target_stub.cpp standing in for the
# Arduino glue), linked with --gc-sections: what the core costs in flash and RAM.
$(BUILD)/core-arm/core.elf: $(ARM_OBJS) test/target_stub.cpp
	$(ARM_CXX) $(ARM_FLAGS) -c test/target_stub.cpp -o $(BUILD)/core-arm/target_stub.o
	$(ARM_CXX) $(ARM_FLAGS) -specs=nano.specs -specs=nosys.specs -Wl,--gc-sections \
		$(BUILD)/core-arm/target_stub.o $(ARM_OBJS) -o $@

target-check: $(BUILD)/core-arm/core.elf
	@echo "portable core for the SAMD21 (cortex-m0plus, -Os), per object:"
	@$(ARM_SIZE) $(ARM_OBJS)
	@echo "linked with a stub HAL (--gc-sections; flash = text + data, RAM = data + bss):"
	@$(ARM_SIZE) $(BUILD)/core-arm/core.elf | awk 'NR==1{print} NR==2{print; printf "flash %d bytes of 262144, RAM %d bytes of 32768\n", $$1+$$2, $$2+$$3}'

# The emulator's image: the same objects as target-check, test/emu_target.cpp in place of the sketch's glue,
# laid out as the SAMD21's memory (test/emu.ld). The host build's board-rule outcomes come from test_core.
EMU := $(BUILD)/emu
PYTHON ?= $(if $(wildcard ../.venv/bin/python),../.venv/bin/python,python3)

$(EMU)/emu.elf: $(ARM_OBJS) test/emu_target.cpp test/emu.ld $(HEADERS)
	@mkdir -p $(EMU)
	$(ARM_CXX) $(ARM_FLAGS) -c test/emu_target.cpp -o $(EMU)/emu_target.o
	$(ARM_CXX) $(ARM_FLAGS) -nostartfiles -specs=nano.specs -specs=nosys.specs -T test/emu.ld -Wl,--gc-sections \
		$(EMU)/emu_target.o $(ARM_OBJS) -o $@

$(EMU)/board_rules.host: $(BUILD)/test_core $(VECTORS)
	@mkdir -p $(EMU)
	./$(BUILD)/test_core $(VECTORS) $@ >/dev/null

CC ?= gcc
$(EMU)/emu_hooks.so: test/emu_hooks.c
	@mkdir -p $(EMU)
	$(CC) -O2 -shared -fPIC -Wall -Wextra -Werror $< -o $@

emulate: $(EMU)/emu.elf $(EMU)/board_rules.host $(EMU)/emu_hooks.so
	$(ARM_OBJCOPY) -O binary $(EMU)/emu.elf $(EMU)/emu.bin
	$(ARM_NM) $(EMU)/emu.elf > $(EMU)/emu.sym
	$(PYTHON) test/emulate.py --image $(EMU)/emu.bin --symbols $(EMU)/emu.sym --vectors $(VECTORS) \
		--host-trace $(EMU)/board_rules.host --hooks $(EMU)/emu_hooks.so

# libFuzzer when clang++ links it (Debian: clang and libclang-rt-dev), otherwise the harness's own
# seeded generator; either way every input runs under ASan and UBSan and any report fails the target.
fuzz: $(FUZZ_SRC) $(HEADERS)
	@mkdir -p $(BUILD)/fuzz-corpus
	@if echo 'extern "C" int LLVMFuzzerTestOneInput(const unsigned char*, unsigned long) { return 0; }' | \
	    $(CLANGXX) -x c++ -fsanitize=fuzzer - -o $(BUILD)/.fuzz-probe >/dev/null 2>&1; then \
	  echo "fuzz: libFuzzer ($(CLANGXX)), $(FUZZ_RUNS) inputs in $(FUZZ_JOBS) jobs"; \
	  $(CLANGXX) -std=c++11 -O1 -g -fsanitize=fuzzer $(FUZZ_SAN) $(FUZZ_SRC) -o $(BUILD)/fuzz_board && \
	  rm -f $(BUILD)/fuzz-*.log && python3 test/fuzz_seeds.py $(VECTORS) $(BUILD)/fuzz-seeds && \
	  (cd $(BUILD) && ./fuzz_board -jobs=$(FUZZ_JOBS) -workers=$(FUZZ_JOBS) -runs=$$(( $(FUZZ_RUNS) / $(FUZZ_JOBS) )) \
	    -seed=1 -max_len=256 -print_final_stats=1 fuzz-corpus fuzz-seeds >/dev/null 2>&1); \
	  cat $(BUILD)/fuzz-*.log | grep -E "^(==[0-9]+==ERROR|SUMMARY|.*runtime error)"; \
	  total=0; for n in $$(sed -n 's/^stat::number_of_executed_units: *//p' $(BUILD)/fuzz-*.log); do \
	    total=$$((total + n)); done; \
	  echo "fuzz: $$total inputs, $$(cat $(BUILD)/fuzz-*.log | grep -c 'ERROR\|runtime error') failures (sanitizer reports, broken invariants)"; \
	  grep -h "invariant broken" $(BUILD)/fuzz-*.log; \
	  ! grep -q "ERROR\|runtime error\|SUMMARY" $(BUILD)/fuzz-*.log && test "$$total" -ge "$(FUZZ_RUNS)"; \
	else \
	  echo "fuzz: no libFuzzer here; the seeded generator with $(CXX), $(FUZZ_RUNS) inputs"; \
	  $(CXX) -std=c++11 -O1 -g -DHPS_FUZZ_STANDALONE $(FUZZ_SAN) $(FUZZ_SRC) -o $(BUILD)/fuzz_board_standalone && \
	  ./$(BUILD)/fuzz_board_standalone $(FUZZ_RUNS) 1; \
	fi

clean:
	rm -rf $(BUILD)
