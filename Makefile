# The two commands of the README. Everything else is plain CMake (see CMakePresets.json).
PRESET ?= release
BUILD_DIR := $(if $(filter release,$(PRESET)),build,build-$(PRESET))

.PHONY: demo test build bootstrap clean

DEMO := out/demo
PIROUETTE := ./$(BUILD_DIR)/pirouette

# The built-in default, nothing downloaded: dance the built-in choreography, learn a behaviour
# model from it, film the held-out test phrase in the studio, carve one frame's visual hull,
# then evaluate a particle batch on the device. (The tracker joins this chain when it exists.)
demo: build
	@mkdir -p $(DEMO)
	$(PIROUETTE) choreo training -o $(DEMO)/training.bvh
	$(PIROUETTE) learn -o $(DEMO)/choreo.motion $(DEMO)/training.bvh
	$(PIROUETTE) choreo test -o $(DEMO)/test.bvh
	$(PIROUETTE) learn --eval $(DEMO)/choreo.motion $(DEMO)/test.bvh | tail -1
	$(PIROUETTE) render --motion $(DEMO)/test.bvh -o $(DEMO)/test-seq --force
	$(PIROUETTE) hull $(DEMO)/test-seq --frame 300 -o $(DEMO)/hull.ply --overlay $(DEMO)/hull.png
	$(PIROUETTE) demo

test: build
	ctest --preset $(PRESET)

build: bootstrap
	@[ -f $(BUILD_DIR)/CMakeCache.txt ] || cmake --preset $(PRESET) >/dev/null
	cmake --build --preset $(PRESET)

bootstrap:
	@scripts/bootstrap.sh

clean:
	rm -rf build build-debug build-asan out
