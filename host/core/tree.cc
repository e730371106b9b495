#include "core/tree.h"

#include "core/error.h"

namespace pirouette {

std::vector<int> depthFirstOrder(const std::vector<int>& parents) {
  if (parents.empty() || parents[0] != -1) throw Error("tree: node 0 must be the root");
  std::vector<std::vector<int>> children(parents.size());
  for (std::size_t n = 1; n < parents.size(); ++n) {
    if (parents[n] < 0 || parents[n] >= static_cast<int>(parents.size())) throw Error("tree: bad parent index");
    children[parents[n]].push_back(static_cast<int>(n));
  }
  std::vector<int> order;
  std::vector<int> stack = {0};
  while (!stack.empty()) {
    const int n = stack.back();
    stack.pop_back();
    order.push_back(n);
    for (auto c = children[n].rbegin(); c != children[n].rend(); ++c) stack.push_back(*c);
  }
  if (order.size() != parents.size()) throw Error("tree: not every node is reachable from the root");
  return order;
}

}  // namespace pirouette
