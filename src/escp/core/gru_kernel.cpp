// The GRU recurrence of the context encoder, forward and backward, from a zero state (or, with
// forward_from, from a given one: osi's and dm's stored episode state; no gradient reaches it).
//
// PyTorch's GRU on a CPU runs each of the T steps as a dozen separate tensor operations,
// forward and backward; at the encoder's sizes (256 windows x 64 units) each is too small to
// amortise its dispatch and memory traffic, and the recurrence costs more than its products.
// Here each step is one matrix product (at::mm, the library's) and one pass over the gates,
// which also adds the biases.
// The input products over all steps (x W_ih^T + b_ih) are the caller's: one big product that
// autograd differentiates, in bf16 where the caller asks.
//
// Gate order and formulas are torch.nn.GRU's:
//   r = sigmoid(gi_r + gh_r), z = sigmoid(gi_z + gh_z), n = tanh(gi_n + r * gh_n),
//   h' = (1 - z) n + z h, with gh = h W_hh^T + b_hh.
// Shapes: T steps, B windows, H units; gi [T, B, 3H] time-major. Packed seeds (K GRUs of the
// same sizes, trained together) pass gi [K, T, B, 3H], W_hh [K, 3H, H], b_hh [K, 3H]: each
// step is then one batched product (at::bmm) for all K, and the gate pass runs over K B rows.
// (at::baddbmm, with its bias, measured much slower than at::bmm at these sizes.)

#include <torch/extension.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace {

// exp in a form the compiler vectorises (no libm calls, no branches): 2^k * e^f with
// k = round(x log2 e) by the 1.5 * 2^23 trick, |f| <= ln(2) / 2 and e^f by its degree-7 Taylor
// polynomial (relative error below 1e-8 there); x is clamped where float exp over/underflows.
// The clamp is two plain selects (a NaN passes through). GCC 12 turns selects into vector
// blends only with -fno-trapping-math (fused_gru.py's flags): without it the forward loops stay
// scalar; std::fmin would stay scalar even with it, on its NaN rules.
inline float vexp(float x) {
  x = x < -87.0f ? -87.0f : x;
  x = x > 88.0f ? 88.0f : x;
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
  const bool packed = gi.dim() == 4;
  TORCH_CHECK((gi.dim() == 3 || packed) && gi.size(-1) % 3 == 0,
              "gi must be [T, B, 3H] or, packed, [K, T, B, 3H]");
  TORCH_CHECK(gi.scalar_type() == at::kFloat || gi.scalar_type() == at::kBFloat16,
              "the fused GRU reads float32 or bfloat16 input gates");
  TORCH_CHECK(w_hh.scalar_type() == at::kFloat && b_hh.scalar_type() == at::kFloat,
              "the fused GRU's hidden weights are float32");
  TORCH_CHECK(gi.device().is_cpu(), "the fused GRU runs on the CPU");
  const int64_t hidden = gi.size(-1) / 3;
  if (packed) {
    const int64_t packs = gi.size(0);
    TORCH_CHECK(w_hh.sizes() == at::IntArrayRef({packs, 3 * hidden, hidden}),
                "packed w_hh must be [K, 3H, H]");
    TORCH_CHECK(b_hh.sizes() == at::IntArrayRef({packs, 3 * hidden}), "packed b_hh must be [K, 3H]");
  } else {
    TORCH_CHECK(w_hh.sizes() == at::IntArrayRef({3 * hidden, hidden}), "w_hh must be [3H, H]");
    TORCH_CHECK(b_hh.sizes() == at::IntArrayRef({3 * hidden}), "b_hh must be [3H]");
  }
}

// out = a b for every pack: at::mm for a single GRU (K = 1), else one at::bmm; a's packs may
// lie apart (a step of the states [K, T + 1, B, H]).
void products(at::Tensor& out, const at::Tensor& a, const at::Tensor& b) {
  if (out.size(0) == 1) {
    at::Tensor single = out[0];
    at::mm_out(single, a[0], b[0]);
  } else {
    at::bmm_out(out, a, b);
  }
}

}  // namespace

// Returns h_T [K, B, H] and what the backward reads: the states h_0..h_T [K, T + 1, B, H],
// the gates r, z, n [K, T, B, H] and the hidden part of n's pre-activation gh_n [K, T, B, H];
// all float32. gi is [K, T, B, 3H]; a single GRU is K = 1.
template <typename Gate>
std::vector<at::Tensor> forward_impl(const at::Tensor& gi, const at::Tensor& w_hh,
                                     const at::Tensor& b_hh, const at::Tensor* h0) {
  const int64_t packs = gi.size(0), steps = gi.size(1), batch = gi.size(2);
  const int64_t hidden = gi.size(3) / 3;
  const auto options = gi.options().dtype(at::kFloat);
  at::Tensor states = at::zeros({packs, steps + 1, batch, hidden}, options);
  if (h0 != nullptr) {
    states.select(1, 0).copy_(*h0);
  }
  at::Tensor r_all = at::empty({packs, steps, batch, hidden}, options);
  at::Tensor z_all = at::empty({packs, steps, batch, hidden}, options);
  at::Tensor n_all = at::empty({packs, steps, batch, hidden}, options);
  at::Tensor ghn_all = at::empty({packs, steps, batch, hidden}, options);
  at::Tensor gh = at::empty({packs, batch, 3 * hidden}, options);
  const at::Tensor w_t = w_hh.contiguous().transpose(1, 2);
  const at::Tensor bias = b_hh.contiguous();
  const int64_t rows = steps * batch * hidden;  // one pack's [T, B, H] block
  for (int64_t t = 0; t < steps; ++t) {
    products(gh, states.select(1, t), w_t);  // h W^T; b_hh is added below
    for (int64_t k = 0; k < packs; ++k) {
      const Gate* gi_t = pointer<Gate>(gi) + (k * steps + t) * batch * 3 * hidden;
      const float* gh_t = gh.data_ptr<float>() + k * batch * 3 * hidden;
      const float* c = bias.data_ptr<float>() + k * 3 * hidden;
      const float* h = states.data_ptr<float>() + (k * (steps + 1) + t) * batch * hidden;
      float* h_next = const_cast<float*>(h) + batch * hidden;
      const int64_t at_t = k * rows + t * batch * hidden;
      float* r_t = r_all.data_ptr<float>() + at_t;
      float* z_t = z_all.data_ptr<float>() + at_t;
      float* n_t = n_all.data_ptr<float>() + at_t;
      float* ghn_t = ghn_all.data_ptr<float>() + at_t;
      for (int64_t b = 0; b < batch; ++b) {
        const Gate* x = gi_t + b * 3 * hidden;
        const float* y = gh_t + b * 3 * hidden;
        const int64_t row = b * hidden;
#pragma omp simd
        for (int64_t j = 0; j < hidden; ++j) {
          const float r = vsigmoid(load(x, j) + (y[j] + c[j]));
          const float z = vsigmoid(load(x, hidden + j) + (y[hidden + j] + c[hidden + j]));
          const float ghn = y[2 * hidden + j] + c[2 * hidden + j];
          const float n = vtanh(load(x, 2 * hidden + j) + r * ghn);
          r_t[row + j] = r;
          z_t[row + j] = z;
          n_t[row + j] = n;
          ghn_t[row + j] = ghn;
          h_next[row + j] = n + z * (h[row + j] - n);
        }
      }
    }
  }
  at::Tensor last = states.select(1, steps).clone();
  return {last, states, r_all, z_all, n_all, ghn_all};
}

std::vector<at::Tensor> forward_with(at::Tensor gi, at::Tensor w_hh, at::Tensor b_hh,
                                     const at::Tensor* h0) {
  check_inputs(gi, w_hh, b_hh);
  const bool packed = gi.dim() == 4;
  gi = packed ? gi.contiguous() : gi.contiguous().unsqueeze(0);
  if (!packed) {
    w_hh = w_hh.unsqueeze(0);
    b_hh = b_hh.unsqueeze(0);
  }
  at::Tensor start;
  if (h0 != nullptr) {
    TORCH_CHECK(h0->scalar_type() == at::kFloat, "the fused GRU's initial state is float32");
    start = packed ? h0->contiguous() : h0->contiguous().unsqueeze(0);
    TORCH_CHECK(start.sizes() == at::IntArrayRef({gi.size(0), gi.size(2), gi.size(3) / 3}),
                "h0 must be [B, H] or, packed, [K, B, H]");
  }
  const at::Tensor* from = h0 != nullptr ? &start : nullptr;
  std::vector<at::Tensor> out = gi.scalar_type() == at::kBFloat16
                                    ? forward_impl<uint16_t>(gi, w_hh, b_hh, from)
                                    : forward_impl<float>(gi, w_hh, b_hh, from);
  if (!packed) {
    out[0] = out[0].squeeze(0);
  }
  return out;
}

std::vector<at::Tensor> gru_forward(at::Tensor gi, at::Tensor w_hh, at::Tensor b_hh) {
  return forward_with(gi, w_hh, b_hh, nullptr);
}

std::vector<at::Tensor> gru_forward_from(at::Tensor gi, at::Tensor w_hh, at::Tensor b_hh,
                                         at::Tensor h0) {
  return forward_with(gi, w_hh, b_hh, &h0);
}

// From dL/dh_T [K, B, H]: dL/dgi [K, T, B, 3H] (in the input gates' dtype), dL/dW_hh
// [K, 3H, H], dL/db_hh [K, 3H].
template <typename Gate>
std::vector<at::Tensor> backward_impl(
    const at::Tensor& grad_last, const at::Tensor& w_hh, const at::Tensor& states,
    const at::Tensor& r_all, const at::Tensor& z_all, const at::Tensor& n_all,
    const at::Tensor& ghn_all, at::ScalarType gate_type) {
  const int64_t packs = r_all.size(0), steps = r_all.size(1), batch = r_all.size(2);
  const int64_t hidden = r_all.size(3);
  const auto options = states.options();
  at::Tensor grad_gi = at::empty({packs, steps, batch, 3 * hidden}, options.dtype(gate_type));
  at::Tensor grad_gh = at::empty({packs, steps, batch, 3 * hidden}, options);
  // dL/dh_t = direct_t + (dL/dgh_t) W: the product lands in `dh`, the direct part in `direct`,
  // and the next step's pass adds them as it reads (no pass of its own).
  at::Tensor dh = grad_last.contiguous().clone();
  at::Tensor dh_direct = at::zeros({packs, batch, hidden}, options);
  const at::Tensor w = w_hh.contiguous();
  const int64_t rows = steps * batch * hidden;
  for (int64_t t = steps - 1; t >= 0; --t) {
    for (int64_t k = 0; k < packs; ++k) {
      const int64_t at_t = k * rows + t * batch * hidden;
      const float* d_product = dh.data_ptr<float>() + k * batch * hidden;
      const float* h = states.data_ptr<float>() + (k * (steps + 1) + t) * batch * hidden;
      const float* r_t = r_all.data_ptr<float>() + at_t;
      const float* z_t = z_all.data_ptr<float>() + at_t;
      const float* n_t = n_all.data_ptr<float>() + at_t;
      const float* ghn_t = ghn_all.data_ptr<float>() + at_t;
      Gate* gi_out = pointer<Gate>(grad_gi) + 3 * at_t;
      float* gh_out = grad_gh.data_ptr<float>() + 3 * at_t;
      float* direct = dh_direct.data_ptr<float>() + k * batch * hidden;
      for (int64_t b = 0; b < batch; ++b) {
        const int64_t row = b * hidden;
        Gate* gi_row = gi_out + b * 3 * hidden;
        float* gh_row = gh_out + b * 3 * hidden;
#pragma omp simd
        for (int64_t j = 0; j < hidden; ++j) {
          const int64_t i = row + j;
          const float d = d_product[i] + direct[i];  // dL/dh_{t+1}
          const float r = r_t[i], z = z_t[i], n = n_t[i];
          const float dn_pre = d * (1.0f - z) * (1.0f - n * n);
          const float dr_pre = dn_pre * ghn_t[i] * r * (1.0f - r);
          const float dz_pre = d * (h[i] - n) * z * (1.0f - z);
          store(gi_row, j, dr_pre);
          store(gi_row, hidden + j, dz_pre);
          store(gi_row, 2 * hidden + j, dn_pre);
          gh_row[j] = dr_pre;
          gh_row[hidden + j] = dz_pre;
          gh_row[2 * hidden + j] = dn_pre * r;
          direct[i] = d * z;
        }
      }
    }
    if (t > 0) {  // dL/dh_0 is not needed: h_0 is the zero state
      products(dh, grad_gh.select(1, t), w);
    }
  }
  const at::Tensor flat_gh = grad_gh.view({packs, steps * batch, 3 * hidden});
  const at::Tensor flat_states = states.narrow(1, 0, steps).reshape({packs, steps * batch, hidden});
  at::Tensor grad_w = packs == 1 ? at::mm(flat_gh[0].t(), flat_states[0]).unsqueeze(0)
                                 : at::bmm(flat_gh.transpose(1, 2), flat_states);
  at::Tensor grad_b = flat_gh.sum(1);
  return {grad_gi, grad_w, grad_b};
}

std::vector<at::Tensor> gru_backward(
    at::Tensor grad_last, at::Tensor w_hh, at::Tensor states, at::Tensor r_all,
    at::Tensor z_all, at::Tensor n_all, at::Tensor ghn_all, bool bf16_gates) {
  const bool packed = w_hh.dim() == 3;
  if (!packed) {
    grad_last = grad_last.unsqueeze(0);
    w_hh = w_hh.unsqueeze(0);
  }
  std::vector<at::Tensor> out =
      bf16_gates ? backward_impl<uint16_t>(grad_last, w_hh, states, r_all, z_all, n_all,
                                           ghn_all, at::kBFloat16)
                 : backward_impl<float>(grad_last, w_hh, states, r_all, z_all, n_all, ghn_all,
                                        at::kFloat);
  if (!packed) {
    for (at::Tensor& grad : out) {
      grad = grad.squeeze(0);
    }
  }
  return out;
}

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("forward", &gru_forward, "GRU recurrence from a zero state: h_T and saved tensors");
  m.def("forward_from", &gru_forward_from, "the same from the state h0 (no gradient to it)");
  m.def("backward", &gru_backward, "its gradients: d gi, d W_hh, d b_hh");
}
