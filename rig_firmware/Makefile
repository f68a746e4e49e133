# The rig firmware kit (docs/firmware.md).
#
#   make            host library and test objects, the sanitizer binary, the board image,
#                   its size report (fails over budget or with a double-precision helper)
#   make arm        the board image alone: $(BUILD)/arm/rig_firmware.{elf,bin,hex}
#   make size       the size report of the board image
#   make host       the host library and test objects only (no cross compiler needed)
#   make sanitize   $(BUILD)/asan/rig_fuzz, built with -fsanitize=address,undefined
#   make posix      $(BUILD)/posix/rig_posix: the firmware as a Linux process, on SocketCAN,
#                   sma_local or serial, its pins on a socket to the simulated hardware
#                   (port/posix/; sma-hil builds it on first use: docs/firmware.md)
#   make BUILD=DIR  build elsewhere (the tests do, in a temporary directory)
#
# The generated sources (generated/) are committed: regenerate them with
# `python rig_firmware/gen.py` after editing the DBC or to take another bench file.

BUILD ?= build
HOST_CC ?= cc
ARM_PREFIX ?= arm-none-eabi-
FLASH_BUDGET ?= 32768
RAM_BUDGET ?= 8192

CORE_SRC := src/rig_core.c src/e2e.c src/serial_frame.c src/rig_main.c \
            generated/sma_rig.c generated/sma_rig_protocol.c
HOST_TEST_SRC := host/hal_script.c host/rig_fuzz.c
POSIX_DIR := port/posix
POSIX_SRC := $(wildcard $(POSIX_DIR)/*.c)
BOARD_DIR := board/nucleo_f446re
BOARD_SRC := $(BOARD_DIR)/startup.c $(BOARD_DIR)/board.c $(BOARD_DIR)/main.c
INCLUDES := -Iinclude -Isrc -Igenerated -Ihost
HEADERS := $(wildcard include/*.h src/*.h generated/*.h host/*.h $(BOARD_DIR)/*.h)
WARN := -std=c11 -Wall -Wextra -Werror

HOST_CFLAGS := $(WARN) -O2 -g -fPIC $(INCLUDES)
POSIX_CFLAGS := $(WARN) -O2 -g $(INCLUDES) -I$(POSIX_DIR)
ASAN_CFLAGS := $(WARN) -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all \
               -fno-omit-frame-pointer $(INCLUDES)
ARM_CFLAGS := $(WARN) -Wdouble-promotion -Os -g -mcpu=cortex-m4 -mthumb -mfloat-abi=hard \
              -mfpu=fpv4-sp-d16 -ffunction-sections -fdata-sections -fno-common \
              $(INCLUDES) -I$(BOARD_DIR)
ARM_LDFLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -nostartfiles \
               --specs=nano.specs -T$(BOARD_DIR)/stm32f446re.ld -Wl,--gc-sections \
               -Wl,-Map=$(BUILD)/arm/rig_firmware.map
# soft-float double helpers of libgcc: __aeabi_d* (arithmetic, compares, conversions from
# double), __aeabi_*2d (conversions to double), and their GNU names (__adddf3, ...)
DOUBLE_HELPERS := '__aeabi_d|__aeabi_[a-z0-9]*2d$$|df[23]$$|dfsf|sfdf|dfdi|dfsi|floatsidf|floatdidf|floatunsidf'

ELF := $(BUILD)/arm/rig_firmware.elf
HOST_OBJ := $(patsubst %.c,$(BUILD)/host/%.o,$(CORE_SRC) $(HOST_TEST_SRC))
ASAN_OBJ := $(patsubst %.c,$(BUILD)/asan/%.o,$(CORE_SRC) $(HOST_TEST_SRC))
ARM_OBJ := $(patsubst %.c,$(BUILD)/arm/%.o,$(CORE_SRC) $(BOARD_SRC))
POSIX_OBJ := $(patsubst %.c,$(BUILD)/posix/%.o,$(CORE_SRC) $(POSIX_SRC))

.PHONY: all host sanitize arm size posix clean
all: host sanitize posix arm size

host: $(BUILD)/host/librigfw.a $(filter $(BUILD)/host/host/%,$(HOST_OBJ))
sanitize: $(BUILD)/asan/rig_fuzz
arm: $(ELF) $(ELF:.elf=.bin) $(ELF:.elf=.hex)

$(BUILD)/host/%.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -c $< -o $@

$(BUILD)/host/librigfw.a: $(filter-out $(BUILD)/host/host/%,$(HOST_OBJ))
	$(AR) rcs $@ $^

posix: $(BUILD)/posix/rig_posix

$(BUILD)/posix/%.o: %.c $(HEADERS) $(wildcard $(POSIX_DIR)/*.h)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(POSIX_CFLAGS) -c $< -o $@

$(BUILD)/posix/rig_posix: $(POSIX_OBJ)
	$(HOST_CC) $^ -lm -o $@

$(BUILD)/asan/%.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(ASAN_CFLAGS) -c $< -o $@

$(BUILD)/asan/rig_fuzz: $(ASAN_OBJ)
	$(HOST_CC) -fsanitize=address,undefined $^ -lm -o $@

$(BUILD)/arm/%.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(ARM_PREFIX)gcc $(ARM_CFLAGS) -c $< -o $@

$(ELF): $(ARM_OBJ) $(BOARD_DIR)/stm32f446re.ld
	$(ARM_PREFIX)gcc $(ARM_LDFLAGS) $(ARM_OBJ) -o $@

%.bin: %.elf
	$(ARM_PREFIX)objcopy -O binary $< $@

%.hex: %.elf
	$(ARM_PREFIX)objcopy -O ihex $< $@

# flash = text + data (what is programmed), RAM = data + bss + the stack section
size: $(ELF)
	@$(ARM_PREFIX)size $(ELF)
	@$(ARM_PREFIX)size $(ELF) | awk -v fb=$(FLASH_BUDGET) -v rb=$(RAM_BUDGET) 'NR == 2 { \
	    f = $$1 + $$2; r = $$2 + $$3; \
	    printf "flash %d of %d B, RAM %d of %d B (stack included)\n", f, fb, r, rb; \
	    if (f > fb || r > rb) { print "OVER BUDGET"; exit 1 } }'
	@if $(ARM_PREFIX)nm $(ELF) | grep -E $(DOUBLE_HELPERS); then \
	    echo "double-precision helpers linked (above): the 1 kHz path must be single precision"; \
	    exit 1; \
	else echo "no double-precision helper linked (nm: no __aeabi_d*, no *df* helper)"; fi

clean:
	rm -rf $(BUILD)
