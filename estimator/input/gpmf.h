// The exposure a camera recorded for every frame, from the file's own
// metadata: the SHUT stream of GoPro's GPMF telemetry (gopro/gpmf-parser,
// docs/README.md there). It is the truth the pixels' estimate can be
// checked against on real footage (docs/RESULTS.md, "Real camera clips").
//
// Two readers, each bounds-checked and with no library behind it:
//  - the ISO-BMFF (MP4/MOV) box tree: moov > trak > mdia > minf > stbl, the
//    track whose sample description is 'gpmd' (GoPro's handler is 'meta');
//    its samples from stsz/stz2, stco/co64, stsc, and their times from stts
//    and mdhd's timescale. 64-bit box sizes (size 1) and size 0 ("to the end
//    of the parent") are read;
//  - GPMF KLV in each sample: a 4-character key, a type byte, a struct size
//    byte, a big-endian 16-bit repeat count, then struct size x repeat bytes
//    padded to 4. Type 0 is a nested container (DEVC, STRM); within one
//    container SCAL (divisors) and TYPE (the layout of a '?' struct) apply
//    to the data keys that follow them. SHUT holds one exposure per frame,
//    in seconds.
//
// What is an error and what is "nothing recorded": a file that is not
// ISO-BMFF (a frame folder, an AVI, a PNG), or one without a GPMF track, or
// a GPMF track without SHUT, records nothing (nullopt, no error). A file
// that is ISO-BMFF but whose boxes or GPMF are corrupt (a length beyond its
// parent or the file, a truncated header, a table that does not cover its
// samples, a SHUT that is not a positive finite number) throws
// Error(BadInput) naming what is wrong: the camera's record cannot be
// trusted there, and saying so beats a silent "none". Nothing is read past
// a length that was not checked against its parent first.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace ss::est {

// One sample of a GPMF track (GoPro writes one a second).
struct GpmfSample {
  double time_s = 0, duration_s = 0;  // from stts and the track's timescale
  std::vector<uint8_t> payload;
};

// The GPMF track's samples; nullopt when `path` is not ISO-BMFF or has no
// 'gpmd' track (a folder or a missing file: nullopt too).
std::optional<std::vector<GpmfSample>> read_gpmf_track(const std::string& path);

// Every SHUT value in one GPMF payload, in order, SCAL applied (seconds).
// Empty when the payload has no SHUT stream; Error(BadInput) when corrupt.
std::vector<double> gpmf_shutter_values(const uint8_t* data, size_t size);

// One frame's recorded exposure: the sample it came from, and its time (the
// sample's start plus its share of the sample's duration).
struct RecordedFrame {
  double exposure_s = 0;
  int64_t sample = 0;
  double time_s = 0;
};

// The per-frame exposures of `path`; nullopt when it records none (above).
std::optional<std::vector<RecordedFrame>> read_recorded_exposure(const std::string& path);

// What `estimate` reports beside its own reading. alpha_recorded = median
// exposure x fps (the estimate's fps); nullopt without a frame rate.
struct ExposureSummary {
  double median_s = 0, min_s = 0, max_s = 0;
  int64_t frames = 0;
  std::optional<double> alpha;
  std::string source = "GPMF SHUT";
};
// `frames` must not be empty.
ExposureSummary summarise_exposure(const std::vector<RecordedFrame>& frames, std::optional<double> fps);

}  // namespace ss::est
