// Writes libstdcxx12-sort.txt: the order in which GCC 12's libstdc++ std::sort and
// std::partial_sort(first, last, last) (the heapsort that introsort falls back to) leave keys
// with many ties, and std::sort on inputs that exhaust its depth limit. Each line: the
// function, the keys in input order, `|`, the input positions in sorted order.
// Build and run: g++ -O2 -std=c++17 libstdcxx_sort.cc -o /tmp/gen && /tmp/gen > libstdcxx12-sort.txt
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <vector>

static uint64_t state = 20260;
static uint64_t next() {  // xorshift64
  state ^= state << 13;
  state ^= state >> 7;
  state ^= state << 17;
  return state;
}

static void emit(const char* name, const std::vector<int>& keys, bool heap) {
  std::vector<int> pos(keys.size());
  for (size_t i = 0; i < pos.size(); ++i) pos[i] = static_cast<int>(i);
  auto less = [&](int a, int b) { return keys[a] < keys[b]; };
  if (heap) {
    std::partial_sort(pos.begin(), pos.end(), pos.end(), less);
  } else {
    std::sort(pos.begin(), pos.end(), less);
  }
  std::printf("%s", name);
  for (int k : keys) std::printf(" %d", k);
  std::printf(" |");
  for (int p : pos) std::printf(" %d", p);
  std::printf("\n");
}

// McIlroy's adversary ("A killer adversary for quicksort", 1999): the input on which
// std::sort's quicksort degenerates, so that the introsort falls back to heapsort.
static std::vector<int> killer(int n) {
  const int gas = n;
  std::vector<int> val(n, gas), pos(n);
  int solid = 0, candidate = 0;
  for (int i = 0; i < n; ++i) pos[i] = i;
  std::sort(pos.begin(), pos.end(), [&](int x, int y) {
    if (val[x] == gas && val[y] == gas) val[x == candidate ? x : y] = solid++;
    if (val[x] == gas) candidate = x;
    else if (val[y] == gas) candidate = y;
    return val[x] < val[y];
  });
  return val;
}

int main() {
  const int cases[][2] = {{16, 3}, {17, 3}, {40, 4}, {83, 6}, {128, 10}, {300, 7}, {1000, 40}};
  for (const auto& c : cases) {
    std::vector<int> keys(c[0]);
    for (int& k : keys) k = static_cast<int>(next() % c[1]);
    emit("std::sort", keys, false);
    emit("std::partial_sort", keys, true);
  }
  // The adversary's input with every key halved (ties in pairs), and as it is.
  for (int n : {200, 500}) {
    std::vector<int> keys = killer(n);
    for (int& k : keys) k /= 2;
    emit("std::sort", keys, false);
  }
  emit("std::sort", killer(300), false);
  return 0;
}
