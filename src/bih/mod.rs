//! Bounding interval hierarchy (Wächter & Keller 2006): build on the CPU, traverse on CPU and GPU.
