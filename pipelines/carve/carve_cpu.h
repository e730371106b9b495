#pragma once
// The carve pass's CPU reference: the level-by-level hierarchy of carve_layout.h in plain
// loops, in float like the shader, so that the two differ only at exact classification ties.
#include "pipelines/carve/carve.h"

namespace pirouette::carve {

class CarveCpu final : public VoxelCarver {
 public:
  std::string name() const override { return "cpu"; }

 protected:
  void upload(bool) override {}
  CarveResult evaluate() override;
};

}  // namespace pirouette::carve
