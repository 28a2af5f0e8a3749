// HTK-compatible MFCC front end (the paper's Section 5 audio features).
//
// Vocabulary, as in the HTK Book (ch. 5) and HTK's HSigP.c:
//   sample      one audio sample on the 16-bit integer scale (a float in [-32768, 32767]).
//   window      WINDOWSIZE samples (25 ms = 400 samples at 16 kHz) analysed as one frame.
//   frame       one output vector; frame t's window starts at sample t * shift (10 ms = 160 samples),
//               so the frame rate is 100 Hz. Only complete windows make frames, as in HTK:
//               frames = (samples - window) / shift + 1, or none when samples < window.
//   statics     c1..cN (NUMCEPS) then E (log raw energy): the MFCC_E part of a frame.
//   deltas      regression over +-DELTAWINDOW frames of the statics; accelerations are the same
//               regression, over +-ACCWINDOW frames, of the deltas. Edges replicate the first/last
//               frame, as HTK does for a whole file.
// A frame of MFCC_E_D_A is [statics, deltas, accelerations]: 13 * 3 = 39 values by default.
//
// The same code serves files and live pipelines: OnlineMfcc accepts samples as they come and hands out
// frames as soon as their deltas and accelerations are known (accel + delta window frames of look-ahead);
// InputFinished() releases the rest with replicated edges. ComputeMfcc() is the batch form of the same.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace chmm {

// Every setting of the front end, with HTK's configuration names. Defaults are the paper's set-up:
// MFCC_E_D_A, 16 kHz, 25 ms Hamming window, 10 ms shift, 26 channels, 12 cepstra.
struct MfccOptions {
  double sample_rate = 16000.0;  // SOURCERATE = 625 (in 100 ns units)
  double window_ms = 25.0;       // WINDOWSIZE = 250000.0
  double shift_ms = 10.0;        // TARGETRATE = 100000.0
  double preemph = 0.97;         // PREEMCOEF, applied per frame (HTK's PreEmphasise)
  bool use_hamming = true;       // USEHAMMING = T
  int num_chans = 26;            // NUMCHANS
  int num_ceps = 12;             // NUMCEPS (c1..cN; c0 is not produced)
  int cep_lifter = 22;           // CEPLIFTER
  double lo_freq = -1.0;         // LOFREQ; < 0 means 0 Hz
  double hi_freq = -1.0;         // HIFREQ; < 0 means the Nyquist frequency
  bool use_power = false;        // USEPOWER = F: filterbank on the magnitude spectrum
  double mel_floor = 1.0;        // HTK floors each filterbank output at 1.0 before the log
  bool add_energy = true;        // the _E qualifier
  bool raw_energy = true;        // RAWENERGY = T: energy of the raw frame, before pre-emphasis
  // HTK writes LZERO (-1e10) for a frame of digital silence; a floor on the energy (not its log)
  // keeps silence finite so its deltas stay meaningful. 1.0 = log energy >= 0 on the 16-bit scale.
  double energy_floor = 1.0;
  int delta_window = 2;  // DELTAWINDOW; 0 = no _D (and no _A)
  int accel_window = 2;  // ACCWINDOW; 0 = no _A

  // Returns an empty string when the options are usable, else a one-line reason.
  std::string Validate() const;
  int WindowSize() const;  // samples per window (400)
  int FrameShift() const;  // samples per shift (160)
  int FftSize() const;     // next power of two >= WindowSize (512)
  int StaticDim() const;   // num_ceps + add_energy (13)
  int Dim() const;         // StaticDim times 1, 2 or 3 (39)
  double FrameRate() const { return 1000.0 / shift_ms; }
  // HTK parameter kind code (MFCC=6 with _E=0100, _D=0400, _A=01000 octal) and its name.
  uint16_t ParmKind() const;
  std::string ParmKindName() const;
};

// Static features (c1..cN, E) of one window. Holds the precomputed window, filterbank and DCT.
class MfccComputer {
 public:
  explicit MfccComputer(const MfccOptions& opts);  // throws std::invalid_argument on bad options
  ~MfccComputer();
  MfccComputer(const MfccComputer&) = delete;
  MfccComputer& operator=(const MfccComputer&) = delete;

  const MfccOptions& options() const { return opts_; }
  // window: WindowSize() samples; out: StaticDim() values.
  void ComputeStatics(const float* window, float* out) const;
  // The log filterbank outputs of the last ComputeStatics call are not kept; this computes them
  // for tests: out gets num_chans values.
  void ComputeLogFbank(const float* window, double* out) const;

 private:
  struct Impl;
  MfccOptions opts_;
  std::unique_ptr<Impl> impl_;
};

// Streaming MFCC_E[_D[_A]]: accept samples in any chunks, take frames as they are ready.
// The frames are identical, bit for bit, whatever the chunk sizes.
class OnlineMfcc {
 public:
  explicit OnlineMfcc(const MfccOptions& opts);  // throws std::invalid_argument on bad options
  ~OnlineMfcc();

  const MfccOptions& options() const { return computer_.options(); }
  int Dim() const { return dim_; }

  // samples on the 16-bit integer scale. Must not be called after InputFinished() until Reset().
  void AcceptWaveform(const float* samples, size_t n);
  // No more samples: the last frames (whose look-ahead would pass the end) become ready.
  void InputFinished();
  bool IsInputFinished() const { return finished_; }
  // Back to the state of a new object (a new utterance, a flush or a discontinuity).
  void Reset();

  // Frames 0 .. NumFramesReady()-1 are complete; frames below NumFramesTaken() were handed out.
  int64_t NumFramesReady() const;
  int64_t NumFramesTaken() const { return taken_; }
  int64_t NumSamplesAccepted() const { return samples_in_; }
  // Appends every ready frame not yet taken to *out (Dim() floats a frame), returns how many.
  int64_t TakeFrames(std::vector<float>* out);

 private:
  // Frames of one pipeline stage (statics, deltas) kept while a later stage still needs them.
  class FrameStore {
   public:
    explicit FrameStore(int dim) : dim_(dim) {}
    int64_t end() const { return first_ + static_cast<int64_t>(buf_.size() / dim_) - skip_; }
    const float* At(int64_t t) const { return buf_.data() + (t - first_ + skip_) * dim_; }
    float* Append();
    void DropBefore(int64_t t);
    void Clear();

   private:
    int dim_;
    std::vector<float> buf_;
    int64_t first_ = 0;  // frame number of the oldest frame kept
    int64_t skip_ = 0;   // frames at the front of buf_ already dropped (erased lazily)
  };

  void Advance();
  // One regression output (HTK's delta formula) for frame t of `in`, whose frames 0..n-1 exist.
  void Regress(const FrameStore& in, int64_t n, int64_t t, int window, int dim, float* out) const;

  MfccComputer computer_;
  int static_dim_;
  int dim_;
  int win_;
  int shift_;
  int dwin_;  // delta window (0 = none)
  int awin_;  // accel window (0 = none)
  bool finished_ = false;
  int64_t samples_in_ = 0;
  int64_t taken_ = 0;
  std::vector<float> pending_;  // samples not yet consumed; pending_[0] is sample pending_first_
  int64_t pending_first_ = 0;
  FrameStore statics_;
  FrameStore deltas_;
  std::vector<float> ready_;  // complete frames not yet taken, Dim() floats each
};

// Batch form: every frame of a whole utterance, row-major (frames x Dim()).
std::vector<float> ComputeMfcc(const MfccOptions& opts, const float* samples, size_t n,
                               int64_t* num_frames);

}  // namespace chmm
