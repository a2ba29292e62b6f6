//! `std::sort` as GCC 12's libstdc++ implements it (`bits/stl_algo.h`, `bits/stl_heap.h`),
//! step for step, so that an unstable sort with ties gives the same order as a C++ program.
//!
//! Waymo's `Scenario` converter sorts its context agents with `std::sort` and a comparator under
//! which many tracks tie; the order of tied tracks is whatever libstdc++'s introsort leaves, and
//! a stable sort gets some of them the other way round. The algorithm: introsort (quicksort with
//! a median-of-three pivot moved to the front and Hoare's unguarded partition) down to ranges of
//! at most 16 elements, switching to heapsort on a range once the depth limit
//! 2 * floor(log2 n) is spent, then one insertion sort over the whole slice (guarded over the
//! first 16 elements, unguarded after them).
//!
//! libstdc++'s "unguarded" loops rely on the comparator to stop them. Here they are bounded by
//! the range as well: for an irreflexive and asymmetric comparator (`less(a, a)` false, never
//! both `less(a, b)` and `less(b, a)`) the bounds are never reached, so the order is the C++
//! one; for a comparator that breaks even that, where C++ would read out of bounds, the bounds
//! keep this in the slice.

/// Ranges of at most this many elements are left to the final insertion sort
/// (`_S_threshold`).
const THRESHOLD: usize = 16;

/// Sort `v` by `less` exactly as libstdc++'s `std::sort(v.begin(), v.end(), less)` does.
pub fn std_sort<T: Copy>(v: &mut [T], less: &impl Fn(&T, &T) -> bool) {
    let n = v.len();
    if n == 0 {
        return;
    }
    // std::__lg(n) * 2: twice the index of the highest set bit.
    let depth_limit = 2 * (usize::BITS - 1 - n.leading_zeros()) as usize;
    introsort_loop(v, 0, n, depth_limit, less);
    final_insertion_sort(v, less);
}

/// `std::partial_sort(v.begin(), v.end(), v.end(), less)`: libstdc++'s heapsort (what the
/// introsort falls back to on a range whose depth limit is spent).
pub fn heap_sort<T: Copy>(v: &mut [T], less: &impl Fn(&T, &T) -> bool) {
    make_heap(v, less);
    // __sort_heap.
    let mut last = v.len();
    while last > 1 {
        last -= 1;
        pop_heap(&mut v[..=last], less);
    }
}

/// `std::__introsort_loop` on `v[first..last]`.
fn introsort_loop<T: Copy>(v: &mut [T], first: usize, mut last: usize, mut depth_limit: usize, less: &impl Fn(&T, &T) -> bool) {
    while last - first > THRESHOLD {
        if depth_limit == 0 {
            heap_sort(&mut v[first..last], less);
            return;
        }
        depth_limit -= 1;
        let cut = partition_pivot(v, first, last, less);
        introsort_loop(v, cut, last, depth_limit, less);
        last = cut;
    }
}

/// `std::__unguarded_partition_pivot`: the median of `v[first + 1]`, the middle and the last
/// element is swapped to `v[first]` and the rest partitioned around it; returns the cut.
fn partition_pivot<T: Copy>(v: &mut [T], first: usize, last: usize, less: &impl Fn(&T, &T) -> bool) -> usize {
    let mid = first + (last - first) / 2;
    move_median_to_first(v, first, [first + 1, mid, last - 1], less);
    let cut = unguarded_partition(v, first + 1, last, first, less);
    // With an irreflexive, asymmetric comparator the cut is always inside; keep it so (the
    // loop must shrink the range) whatever the comparator.
    cut.clamp(first + 1, last - 1)
}

/// `std::__move_median_to_first(result, a, b, c)`.
fn move_median_to_first<T: Copy>(v: &mut [T], result: usize, [a, b, c]: [usize; 3], less: &impl Fn(&T, &T) -> bool) {
    let lt = |i: usize, j: usize| less(&v[i], &v[j]);
    let median = if lt(a, b) {
        if lt(b, c) {
            b
        } else if lt(a, c) {
            c
        } else {
            a
        }
    } else if lt(a, c) {
        a
    } else if lt(b, c) {
        c
    } else {
        b
    };
    v.swap(result, median);
}

/// `std::__unguarded_partition(first, last, pivot)` (Hoare), bounded by `[pivot, last)`.
fn unguarded_partition<T: Copy>(
    v: &mut [T],
    mut first: usize,
    mut last: usize,
    pivot: usize,
    less: &impl Fn(&T, &T) -> bool,
) -> usize {
    let end = last;
    loop {
        while first < end && less(&v[first], &v[pivot]) {
            first += 1;
        }
        last -= 1;
        while last > pivot && less(&v[pivot], &v[last]) {
            last -= 1;
        }
        if first >= last {
            return first;
        }
        v.swap(first, last);
        first += 1;
    }
}

/// `std::__final_insertion_sort`.
fn final_insertion_sort<T: Copy>(v: &mut [T], less: &impl Fn(&T, &T) -> bool) {
    if v.len() > THRESHOLD {
        insertion_sort(&mut v[..THRESHOLD], less);
        // __unguarded_insertion_sort: the smallest element is in the first 16 by now.
        for i in THRESHOLD..v.len() {
            unguarded_linear_insert(v, i, less);
        }
    } else {
        insertion_sort(v, less);
    }
}

/// `std::__insertion_sort`: an element less than the first goes to the front, any other is
/// moved down until it is not less than its predecessor.
fn insertion_sort<T: Copy>(v: &mut [T], less: &impl Fn(&T, &T) -> bool) {
    for i in 1..v.len() {
        if less(&v[i], &v[0]) {
            v[..=i].rotate_right(1);
        } else {
            unguarded_linear_insert(v, i, less);
        }
    }
}

/// `std::__unguarded_linear_insert` of `v[last]`, bounded by the slice start.
fn unguarded_linear_insert<T: Copy>(v: &mut [T], mut last: usize, less: &impl Fn(&T, &T) -> bool) {
    let val = v[last];
    while last > 0 && less(&val, &v[last - 1]) {
        v[last] = v[last - 1];
        last -= 1;
    }
    v[last] = val;
}

/// `std::__make_heap`.
fn make_heap<T: Copy>(v: &mut [T], less: &impl Fn(&T, &T) -> bool) {
    let len = v.len();
    if len < 2 {
        return;
    }
    let mut parent = (len - 2) / 2;
    loop {
        let value = v[parent];
        adjust_heap(v, parent, len, value, less);
        if parent == 0 {
            return;
        }
        parent -= 1;
    }
}

/// `std::__pop_heap(first, last - 1, last - 1)` on `v = [first, last)`: the top goes to the
/// end, the heap `v[..len - 1]` is restored around the old last element.
fn pop_heap<T: Copy>(v: &mut [T], less: &impl Fn(&T, &T) -> bool) {
    let result = v.len() - 1;
    let value = v[result];
    v[result] = v[0];
    adjust_heap(v, 0, result, value, less);
}

/// `std::__adjust_heap(first, hole, len, value)`: sift the hole down to a leaf along the larger
/// children, then push `value` up from there (`std::__push_heap`).
fn adjust_heap<T: Copy>(v: &mut [T], mut hole: usize, len: usize, value: T, less: &impl Fn(&T, &T) -> bool) {
    let top = hole;
    let mut second_child = hole;
    while second_child < (len - 1) / 2 {
        second_child = 2 * (second_child + 1);
        if less(&v[second_child], &v[second_child - 1]) {
            second_child -= 1;
        }
        v[hole] = v[second_child];
        hole = second_child;
    }
    if len & 1 == 0 && second_child == (len - 2) / 2 {
        second_child = 2 * (second_child + 1);
        v[hole] = v[second_child - 1];
        hole = second_child - 1;
    }
    // __push_heap(first, hole, top, value).
    while hole > top {
        let parent = (hole - 1) / 2;
        if !less(&v[parent], &value) {
            break;
        }
        v[hole] = v[parent];
        hole = parent;
    }
    v[hole] = value;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorts_like_a_sort() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for n in [0usize, 1, 2, 5, 16, 17, 33, 100, 1000] {
            let v: Vec<u64> = (0..n)
                .map(|_| {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    seed % 7
                })
                .collect();
            let (mut a, mut b, mut c) = (v.clone(), v.clone(), v.clone());
            std_sort(&mut a, &|x, y| x < y);
            heap_sort(&mut b, &|x, y| x < y);
            c.sort();
            assert_eq!(a, c, "n = {n}");
            assert_eq!(b, c, "n = {n}");
        }
    }

    #[test]
    fn a_comparator_that_is_not_even_irreflexive_stays_in_bounds() {
        let mut v: Vec<u32> = (0..500).map(|i| (i * 7919) % 503).collect();
        std_sort(&mut v, &|_, _| true);
        std_sort(&mut v, &|a, b| (a ^ b) & 1 == 0);
        assert_eq!(v.len(), 500);
    }
}
