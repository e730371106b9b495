#pragma once
// Trees stored as parent indices (skeletons, kinematic chains).
#include <vector>

namespace pirouette {

// Node indices in depth-first pre-order from root 0, children in index order.
// parents[0] must be -1; every other parent must be a valid index.
std::vector<int> depthFirstOrder(const std::vector<int>& parents);

}  // namespace pirouette
