// The model registry (models/registry.h): a weight file becomes the model
// its `model` and `variant` attributes name, and the default file names
// come from the same table.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cstring>
#include <filesystem>
#include <set>
#include <string>
#include <utility>

#include "core/error.h"
#include "models/interfaces.h"
#include "models/registry.h"
#include "test_env.h"

namespace {

using ss::Error;
using ss::ErrorKind;
using ss::models::ModelKind;

std::string fixture(const std::string& f) { return ss::test::fixture_dir() + "/" + f; }

// A copy of `src` in the test's scratch folder with one root string
// attribute replaced.
std::string with_attr(const std::string& src, const char* key, const char* value) {
  const std::string out = ss::test::scratch_dir("registry") + "/relabelled.h5";
  std::filesystem::copy_file(src, out, std::filesystem::copy_options::overwrite_existing);
  hid_t f = H5Fopen(out.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  H5Adelete(f, key);
  hid_t space = H5Screate(H5S_SCALAR);
  hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, std::strlen(value));
  hid_t a = H5Acreate2(f, key, type, space, H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(a, type, value);
  H5Aclose(a);
  H5Tclose(type);
  H5Sclose(space);
  H5Fclose(f);
  return out;
}

// The message of the BadWeights error f throws ("" and a failure otherwise).
template <class F>
std::string bad_weights_message(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::BadWeights) << e.what();
    return e.what();
  }
  ADD_FAILURE() << "accepted";
  return "";
}

TEST(WeightsRegistry, EveryModelVariantIsRegisteredOnceAndEveryKindHasOne) {
  std::set<std::pair<std::string, std::string>> rows;
  std::set<ModelKind> kinds;
  for (const ss::models::ModelEntry& e : ss::models::model_registry()) {
    EXPECT_TRUE(rows.insert({e.model, e.variant}).second) << e.model << " " << e.variant << " twice";
    EXPECT_NE(std::string(e.default_file), "") << e.model;
    EXPECT_NE(e.make, nullptr) << e.model;
    kinds.insert(e.kind);
  }
  EXPECT_EQ(kinds, (std::set<ModelKind>{ModelKind::OpticalFlow, ModelKind::Blur, ModelKind::BlurLength}));
}

// The CLI's defaults (flow: raft-small.h5; estimate --raft large:
// raft-large.h5; blur: blurnet.h5 or blurlength.h5) are the table's.
TEST(WeightsRegistry, DefaultFileNamesComeFromTheTable) {
  EXPECT_EQ(ss::models::default_weights_file(ModelKind::OpticalFlow), "raft-small.h5");
  EXPECT_EQ(ss::models::default_weights_file(ModelKind::OpticalFlow, "small"), "raft-small.h5");
  EXPECT_EQ(ss::models::default_weights_file(ModelKind::OpticalFlow, "large"), "raft-large.h5");
  EXPECT_EQ(ss::models::default_weights_file(ModelKind::Blur), "blurnet.h5");
  EXPECT_EQ(ss::models::default_weights_file(ModelKind::BlurLength), "blurlength.h5");
  try {
    ss::models::default_weights_file(ModelKind::OpticalFlow, "medium");
    ADD_FAILURE() << "a default file for RAFT-medium";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::Usage);
    EXPECT_NE(std::string(e.what()).find("'medium'"), std::string::npos) << e.what();
  }
}

TEST(WeightsRegistry, FilesBecomeTheModelTheirAttributesName) {
  EXPECT_EQ(ss::models::load_flow_model(fixture("raft_small_random_weights.h5"))->name(), "raft-small");
  EXPECT_EQ(ss::models::load_flow_model(fixture("raft_large_random_weights.h5"))->name(), "raft-large");
  const std::unique_ptr<ss::models::Model> m =
      ss::models::load_model(fixture("raft_large_random_weights.h5"), ModelKind::OpticalFlow);
  EXPECT_NE(dynamic_cast<ss::models::OpticalFlowModel*>(m.get()), nullptr);
  EXPECT_EQ(ss::models::load_blur_model(fixture("blurnet_random_weights.h5"))->name().rfind("blurnet-", 0), 0u);
  const std::string shipped = ss::test::source_dir() + "/weights/blurlength.h5";
  EXPECT_EQ(ss::models::load_blur_length_model(shipped)->name().rfind("blurlength-v", 0), 0u);
}

TEST(WeightsRegistry, AFileOfAnotherKindOrVariantNamesWhatWasExpected) {
  const std::string raft = fixture("raft_small_random_weights.h5"), blurnet = fixture("blurnet_random_weights.h5");
  std::string msg = bad_weights_message([&] { ss::models::load_flow_model(blurnet); });
  EXPECT_NE(msg.find("is for model 'blurnet', expected 'raft'"), std::string::npos) << msg;
  msg = bad_weights_message([&] { ss::models::load_blur_model(raft); });
  EXPECT_NE(msg.find("is for model 'raft', expected 'blurnet'"), std::string::npos) << msg;
  msg = bad_weights_message([&] { ss::models::load_blur_length_model(blurnet); });
  EXPECT_NE(msg.find("is for model 'blurnet', expected 'blurlength'"), std::string::npos) << msg;
  msg = bad_weights_message([&] { ss::models::load_flow_model(with_attr(raft, "variant", "medium")); });
  EXPECT_NE(msg.find("has raft variant 'medium', expected 'small' or 'large'"), std::string::npos) << msg;
}

}  // namespace
