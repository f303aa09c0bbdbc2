// The GRU recurrence of the context encoder, forward and backward, from a zero state.
//
// PyTorch's GRU on a CPU runs each of the T steps as a dozen separate tensor operations,
// forward and backward; at the encoder's sizes (256 windows x 64 units) each is too small to
// amortise its dispatch and memory traffic, and the recurrence costs more than its products.
// Here each step is one matrix product (at::addmm, the library's) and one pass over the gates.
// The input products over all steps (x W_ih^T + b_ih) are the caller's: one big product that
// autograd differentiates, in bf16 where the caller asks.
//
// Gate order and formulas are torch.nn.GRU's:
//   r = sigmoid(gi_r + gh_r), z = sigmoid(gi_z + gh_z), n = tanh(gi_n + r * gh_n),
//   h' = (1 - z) n + z h, with gh = h W_hh^T + b_hh.
// Shapes: T steps, B windows, H units; gi [T, B, 3H] time-major.

#include <torch/extension.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace {

// exp in a form the compiler vectorises (no libm calls, no branches): 2^k * e^f with
// k = round(x log2 e) by the 1.5 * 2^23 trick, |f| <= ln(2) / 2 and e^f by its degree-7 Taylor
// polynomial (relative error below 1e-8 there); x is clamped where float exp over/underflows.
inline float vexp(float x) {
  x = x < -87.0f ? -87.0f : (x > 88.0f ? 88.0f : x);
  const float shifted = x * 1.4426950408889634f + 12582912.0f;
  const float k = shifted - 12582912.0f;
  const float f = x - k * 0.6931471805599453f;
  float p = 1.0f / 5040.0f;
  p = p * f + 1.0f / 720.0f;
  p = p * f + 1.0f / 120.0f;
  p = p * f + 1.0f / 24.0f;
  p = p * f + 1.0f / 6.0f;
  p = p * f + 0.5f;
  p = p * f + 1.0f;
  p = p * f + 1.0f;
  const int32_t bits = (static_cast<int32_t>(k) + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}

// bfloat16 <-> float by their bits (bf16 is a float's upper half), rounding to nearest even,
// so that the loops below read and write bf16 gates without a separate conversion pass.
inline float load(const float* p, int64_t i) { return p[i]; }

inline float load(const uint16_t* p, int64_t i) {
  const uint32_t bits = static_cast<uint32_t>(p[i]) << 16;
  float value;
  std::memcpy(&value, &bits, sizeof value);
  return value;
}

inline void store(float* p, int64_t i, float value) { p[i] = value; }

inline void store(uint16_t* p, int64_t i, float value) {
  uint32_t bits;
  std::memcpy(&bits, &value, sizeof bits);
  bits += 0x7FFFu + ((bits >> 16) & 1u);
  p[i] = static_cast<uint16_t>(bits >> 16);
}

template <typename T>
T* pointer(const at::Tensor& tensor) {
  return reinterpret_cast<T*>(tensor.data_ptr());
}

inline float vsigmoid(float x) { return 1.0f / (1.0f + vexp(-x)); }

inline float vtanh(float x) { return 2.0f / (1.0f + vexp(-2.0f * x)) - 1.0f; }

void check_inputs(const at::Tensor& gi, const at::Tensor& w_hh, const at::Tensor& b_hh) {
  TORCH_CHECK(gi.dim() == 3 && gi.size(2) % 3 == 0, "gi must be [T, B, 3H]");
  TORCH_CHECK(gi.scalar_type() == at::kFloat || gi.scalar_type() == at::kBFloat16,
              "the fused GRU reads float32 or bfloat16 input gates");
  TORCH_CHECK(w_hh.scalar_type() == at::kFloat && b_hh.scalar_type() == at::kFloat,
              "the fused GRU's hidden weights are float32");
  TORCH_CHECK(gi.device().is_cpu(), "the fused GRU runs on the CPU");
  const int64_t hidden = gi.size(2) / 3;
  TORCH_CHECK(w_hh.sizes() == at::IntArrayRef({3 * hidden, hidden}), "w_hh must be [3H, H]");
  TORCH_CHECK(b_hh.sizes() == at::IntArrayRef({3 * hidden}), "b_hh must be [3H]");
}

}  // namespace

// Returns h_T [B, H] and what the backward reads: the states h_0..h_{T-1} [T, B, H], the gates
// r, z, n [T, B, H] and the hidden part of n's pre-activation gh_n [T, B, H]; all float32.
template <typename Gate>
std::vector<at::Tensor> forward_impl(const at::Tensor& gi, const at::Tensor& w_hh,
                                     const at::Tensor& b_hh) {
  const int64_t steps = gi.size(0), batch = gi.size(1), hidden = gi.size(2) / 3;
  const auto options = gi.options().dtype(at::kFloat);
  at::Tensor states = at::zeros({steps + 1, batch, hidden}, options);
  at::Tensor r_all = at::empty({steps, batch, hidden}, options);
  at::Tensor z_all = at::empty({steps, batch, hidden}, options);
  at::Tensor n_all = at::empty({steps, batch, hidden}, options);
  at::Tensor ghn_all = at::empty({steps, batch, hidden}, options);
  at::Tensor gh = at::empty({batch, 3 * hidden}, options);
  const at::Tensor w_t = w_hh.contiguous().t();
  const at::Tensor bias = b_hh.contiguous();
  for (int64_t t = 0; t < steps; ++t) {
    at::addmm_out(gh, bias, states[t], w_t);
    const Gate* gi_t = pointer<Gate>(gi) + t * batch * 3 * hidden;
    const float* gh_t = gh.data_ptr<float>();
    const float* h = states[t].data_ptr<float>();
    float* h_next = states[t + 1].data_ptr<float>();
    float* r_t = r_all[t].data_ptr<float>();
    float* z_t = z_all[t].data_ptr<float>();
    float* n_t = n_all[t].data_ptr<float>();
    float* ghn_t = ghn_all[t].data_ptr<float>();
    for (int64_t b = 0; b < batch; ++b) {
      const Gate* x = gi_t + b * 3 * hidden;
      const float* y = gh_t + b * 3 * hidden;
      const int64_t row = b * hidden;
#pragma omp simd
      for (int64_t j = 0; j < hidden; ++j) {
        const float r = vsigmoid(load(x, j) + y[j]);
        const float z = vsigmoid(load(x, hidden + j) + y[hidden + j]);
        const float ghn = y[2 * hidden + j];
        const float n = vtanh(load(x, 2 * hidden + j) + r * ghn);
        r_t[row + j] = r;
        z_t[row + j] = z;
        n_t[row + j] = n;
        ghn_t[row + j] = ghn;
        h_next[row + j] = n + z * (h[row + j] - n);
      }
    }
  }
  at::Tensor last = states[steps].clone();
  return {last, states.narrow(0, 0, steps), r_all, z_all, n_all, ghn_all};
}

std::vector<at::Tensor> gru_forward(at::Tensor gi, at::Tensor w_hh, at::Tensor b_hh) {
  check_inputs(gi, w_hh, b_hh);
  gi = gi.contiguous();
  if (gi.scalar_type() == at::kBFloat16) {
    return forward_impl<uint16_t>(gi, w_hh, b_hh);
  }
  return forward_impl<float>(gi, w_hh, b_hh);
}

// From dL/dh_T: dL/dgi [T, B, 3H] (in the input gates' dtype), dL/dW_hh [3H, H], dL/db_hh [3H].
template <typename Gate>
std::vector<at::Tensor> backward_impl(
    const at::Tensor& grad_last, const at::Tensor& w_hh, const at::Tensor& states,
    const at::Tensor& r_all, const at::Tensor& z_all, const at::Tensor& n_all,
    const at::Tensor& ghn_all, at::ScalarType gate_type) {
  const int64_t steps = states.size(0), batch = states.size(1), hidden = states.size(2);
  const auto options = states.options();
  at::Tensor grad_gi = at::empty({steps, batch, 3 * hidden}, options.dtype(gate_type));
  at::Tensor grad_gh = at::empty({steps, batch, 3 * hidden}, options);
  at::Tensor dh = grad_last.contiguous().clone();
  at::Tensor dh_direct = at::empty({batch, hidden}, options);
  const at::Tensor w = w_hh.contiguous();
  for (int64_t t = steps - 1; t >= 0; --t) {
    const float* d = dh.data_ptr<float>();
    const float* h = states[t].data_ptr<float>();
    const float* r_t = r_all[t].data_ptr<float>();
    const float* z_t = z_all[t].data_ptr<float>();
    const float* n_t = n_all[t].data_ptr<float>();
    const float* ghn_t = ghn_all[t].data_ptr<float>();
    Gate* gi_out = pointer<Gate>(grad_gi) + t * batch * 3 * hidden;
    float* gh_out = grad_gh[t].data_ptr<float>();
    float* direct = dh_direct.data_ptr<float>();
    for (int64_t b = 0; b < batch; ++b) {
      const int64_t row = b * hidden;
      Gate* gi_row = gi_out + b * 3 * hidden;
      float* gh_row = gh_out + b * 3 * hidden;
#pragma omp simd
      for (int64_t j = 0; j < hidden; ++j) {
        const int64_t i = row + j;
        const float r = r_t[i], z = z_t[i], n = n_t[i];
        const float dn_pre = d[i] * (1.0f - z) * (1.0f - n * n);
        const float dr_pre = dn_pre * ghn_t[i] * r * (1.0f - r);
        const float dz_pre = d[i] * (h[i] - n) * z * (1.0f - z);
        store(gi_row, j, dr_pre);
        store(gi_row, hidden + j, dz_pre);
        store(gi_row, 2 * hidden + j, dn_pre);
        gh_row[j] = dr_pre;
        gh_row[hidden + j] = dz_pre;
        gh_row[2 * hidden + j] = dn_pre * r;
        direct[i] = d[i] * z;
      }
    }
    if (t > 0) {  // dL/dh_0 is not needed: h_0 is the zero state
      at::addmm_out(dh, dh_direct, grad_gh[t], w);
    }
  }
  const at::Tensor flat_gh = grad_gh.view({steps * batch, 3 * hidden});
  at::Tensor grad_w = at::mm(flat_gh.t(), states.reshape({steps * batch, hidden}));
  at::Tensor grad_b = flat_gh.sum(0);
  return {grad_gi, grad_w, grad_b};
}

std::vector<at::Tensor> gru_backward(
    at::Tensor grad_last, at::Tensor w_hh, at::Tensor states, at::Tensor r_all,
    at::Tensor z_all, at::Tensor n_all, at::Tensor ghn_all, bool bf16_gates) {
  if (bf16_gates) {
    return backward_impl<uint16_t>(grad_last, w_hh, states, r_all, z_all, n_all, ghn_all,
                                   at::kBFloat16);
  }
  return backward_impl<float>(grad_last, w_hh, states, r_all, z_all, n_all, ghn_all,
                              at::kFloat);
}

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("forward", &gru_forward, "GRU recurrence from a zero state: h_T and saved tensors");
  m.def("backward", &gru_backward, "its gradients: d gi, d W_hh, d b_hh");
}
