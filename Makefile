# The two commands of the README. Everything else is plain CMake (see CMakePresets.json).
PRESET ?= release
BUILD_DIR := $(if $(filter release,$(PRESET)),build,build-$(PRESET))

.PHONY: demo test build bootstrap clean

demo: build
	./$(BUILD_DIR)/pirouette demo

test: build
	ctest --preset $(PRESET)

build: bootstrap
	@[ -f $(BUILD_DIR)/CMakeCache.txt ] || cmake --preset $(PRESET) >/dev/null
	cmake --build --preset $(PRESET)

bootstrap:
	@scripts/bootstrap.sh

clean:
	rm -rf build build-debug build-asan
