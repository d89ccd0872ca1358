// The process heap's policy for programs that render or read frame after frame in a batch.
//
// glibc's malloc serves a block over its mmap threshold (128 KiB at first, raised to the largest
// block freed so far) with a fresh mapping, and gives the top of its heap back to the kernel once
// more than twice that lies free. A 1280x720 float frame is 3.7 MB, and a rendered frame makes
// and frees about a dozen such buffers: every one of them is returned and faulted in again, page
// by page: on a virtual machine, most of a rendered frame's time (docs/evaluation.md, "Run time").
// Thread-safety: call once, at the start of main, before other threads run.
#pragma once

namespace fima {

// Keeps freed memory in the heap for reuse: blocks up to 32 MiB come from the heap, and up to
// 256 MiB of free heap top is kept instead of being trimmed. The process's resident size then
// stays at its peak instead of following each frame's allocations; use it for batch jobs
// (fima eval, the benchmarks). The long-running reader keeps glibc's defaults, under which its
// soak test's memory goals were measured (docs/reliability.md).
// Does nothing where the C library is not glibc.
void keepFreedMemoryForReuse();

} // namespace fima
