# pcckit firmware example for Cortex-M4F (single-precision FPU), float32 generated solvers.
#
#   make TARGET=stm32f427                 the control-loop firmware for an STM32F427 (build only)
#   make TARGET=mps2-an386 VECTORS=DIR    the test-vector runner for QEMU's mps2-an386
#                                         (DIR holds pcc_test_vectors.h; scripts/firmware-test writes it)
# Options: MODEL_DIR (generated model folder), BUILD (output folder), OPT (optimisation flag),
#          CONTROL=1 (link the C controllers: the PID cascade and the exact active-set QP controller),
#          OSQP=1 (with CONTROL=1: also the same QP solved by OSQP, float32 workspace, for comparison),
#          FILTER=1 (the FK filter in the runtime and in the loop: pcc_loop_use_filter).

TARGET    ?= mps2-an386
MODEL_DIR ?= ../../generated/hku-triple
BUILD     ?= build/$(TARGET)
VECTORS   ?= $(BUILD)
OPT       ?= -O3
CONTROL   ?= 0
OSQP      ?= 0
FILTER    ?= 0
CC        := arm-none-eabi-gcc
SIZE      := arm-none-eabi-size

CPU      := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
WARN     := -std=c99 -pedantic -Wall -Wextra -Werror -Wdouble-promotion
CFLAGS   := $(CPU) $(OPT) $(WARN) -ffunction-sections -fdata-sections -fno-math-errno -fstack-usage -MMD -MP \
            -DPCC_FLOAT -DPCC_WITH_PAPER=0 -DPCC_WITH_CONTROL=$(CONTROL) -DPCC_WITH_FKF=$(FILTER) \
            -DPCC_LOOP_FILTER=$(FILTER) -I../include -I$(MODEL_DIR) -Icommon \
            -I$(TARGET) -I$(VECTORS)
LDFLAGS  := $(CPU) -nostartfiles --specs=nano.specs -Lcommon -T $(TARGET)/$(TARGET).ld \
            -Wl,--gc-sections -Wl,-Map=$(BUILD)/firmware.map
LDLIBS   := -lm -lc -lgcc

SOLVER   := ../src/pcckit.c $(MODEL_DIR)/pcc_functions_float.c
COMMON   := common/startup.c common/control_loop.c
ifeq ($(TARGET),stm32f427)
APP      := stm32f427/board.c stm32f427/main.c
else ifeq ($(TARGET),mps2-an386)
APP      := mps2-an386/semihost.c mps2-an386/main.c
else
$(error unknown TARGET '$(TARGET)' (expected stm32f427 or mps2-an386))
endif

ifeq ($(CONTROL),1)
SOLVER   += ../src/pcc_control.c
ifeq ($(OSQP),1)
# OSQP's embedded solver (float32 workspace) is third-party code, built without -Werror
QP_SRCS  := $(wildcard $(MODEL_DIR)/qp/src/*.c) $(MODEL_DIR)/qp_float/pccqp_workspace.c
CFLAGS   += -DPCC_WITH_OSQP=1 -I$(MODEL_DIR)/qp_float -I$(MODEL_DIR)/qp/inc/public -I$(MODEL_DIR)/qp/inc/private
else
CFLAGS   += -DPCC_WITH_OSQP=0
endif
else
CFLAGS   += -DPCC_WITH_OSQP=0
endif

SRCS := $(SOLVER) $(COMMON) $(APP)
OBJS := $(addprefix $(BUILD)/,$(notdir $(SRCS:.c=.o)))
QP_OBJS := $(addprefix $(BUILD)/qp_,$(notdir $(QP_SRCS:.c=.o)))
vpath %.c $(sort $(dir $(SRCS) $(QP_SRCS)))

$(BUILD)/firmware.elf: $(OBJS) $(QP_OBJS) $(TARGET)/$(TARGET).ld common/cortex_m.ld.inc
	$(CC) $(LDFLAGS) $(OBJS) $(QP_OBJS) $(LDLIBS) -o $@
	$(SIZE) $@

$(BUILD)/%.o: %.c | $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/qp_%.o: %.c | $(BUILD)
	$(CC) $(CPU) $(OPT) -std=c99 -w -fsingle-precision-constant -ffunction-sections -fdata-sections -fno-math-errno \
	    $(CFLAGS) -c $< -o $@

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

-include $(OBJS:.o=.d)

.PHONY: clean
