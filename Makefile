# The two commands of the README. Everything else is plain CMake (see CMakePresets.json).
PRESET ?= release
BUILD_DIR := $(if $(filter release,$(PRESET)),build,build-$(PRESET))

.PHONY: demo test build bootstrap clean

DEMO := out/demo
PIROUETTE := ./$(BUILD_DIR)/pirouette

# The built-in default, nothing downloaded: dance the built-in choreography, learn a behaviour
# model from it, film the held-out test phrase in the studio, carve one frame's visual hull,
# track the first five seconds without ground truth and score them, compare the VLMM tracker
# with both baselines on the first three, then evaluate a particle batch on the device. The
# test phrase is filmed as BMP frames: the same pixels as PNG, read 60 times faster (reading
# four PNG frames took 8.8 ms here, a quarter of a tracked frame), for 620 MB of disk, not 370.
demo: build
	@mkdir -p $(DEMO)
	$(PIROUETTE) choreo training -o $(DEMO)/training.bvh
	$(PIROUETTE) learn -o $(DEMO)/choreo.motion $(DEMO)/training.bvh
	$(PIROUETTE) choreo test -o $(DEMO)/test.bvh
	$(PIROUETTE) learn --eval $(DEMO)/choreo.motion $(DEMO)/test.bvh | tail -1
	$(PIROUETTE) render --motion $(DEMO)/test.bvh -o $(DEMO)/test-seq --format bmp --force
	$(PIROUETTE) hull $(DEMO)/test-seq --frame 300 -o $(DEMO)/hull.ply --overlay $(DEMO)/hull.png
	$(PIROUETTE) track $(DEMO)/test-seq --model $(DEMO)/choreo.motion -o $(DEMO)/track --frames 0:150 --force
	$(PIROUETTE) eval $(DEMO)/track $(DEMO)/test-seq
	$(PIROUETTE) compare $(DEMO)/test-seq --model $(DEMO)/choreo.motion -o $(DEMO)/compare --frames 0:90 --force
	@echo "pictures: $(DEMO)/hull.png $(DEMO)/track/error.png $(DEMO)/compare/compare.png; motion: $(DEMO)/track/poses.bvh"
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
