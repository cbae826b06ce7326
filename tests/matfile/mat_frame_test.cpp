// The frames of a MAT import in a child process: round trips, and refusals of truncated,
// oversized and trailing bytes.
#include "jointlab/matfile/mat_frame.h"

#include <gtest/gtest.h>

#include <string>

namespace jointlab::matfile {
namespace {

MatSelection Selection() {
  MatSelection sel;
  sel.t = "rec.t";
  sel.u = "runs{2}";
  sel.y = "x[:,0]";
  sel.dt = 0.001;
  sel.max_bytes = 12345;
  sel.max_samples = 678;
  sel.max_variable_bytes = 9999;
  sel.keep = {"vir", "rec.force[1,:]"};
  return sel;
}

TEST(MatImportFrame, RequestRoundTrips) {
  const std::string bytes("MATLAB 5.0\0\1\2\xff", 14);
  const std::string frame = EncodeMatRequest(bytes, Selection());
  EXPECT_EQ(frame, EncodeMatRequestHead(bytes.size(), Selection()) + bytes);
  EXPECT_LE(frame.size(), MaxMatRequestBytes(bytes.size()));
  MatRequest req;
  ASSERT_TRUE(DecodeMatRequest(frame, 100, req).ok());
  EXPECT_EQ(req.bytes, bytes);
  EXPECT_EQ(req.sel.t, "rec.t");
  EXPECT_EQ(req.sel.u, "runs{2}");
  EXPECT_EQ(req.sel.y, "x[:,0]");
  EXPECT_EQ(req.sel.dt, 0.001);
  EXPECT_EQ(req.sel.max_bytes, 12345u);
  EXPECT_EQ(req.sel.max_samples, 678u);
  EXPECT_EQ(req.sel.max_variable_bytes, 9999u);
  EXPECT_EQ(req.sel.keep, (std::vector<std::string>{"vir", "rec.force[1,:]"}));
}

TEST(MatImportFrame, RequestRefusesTruncatedOversizedAndTrailingBytes) {
  const std::string frame = EncodeMatRequest("0123456789", Selection());
  MatRequest req;
  for (size_t n = 0; n < frame.size(); ++n) {
    const Status st = DecodeMatRequest(frame.substr(0, n), 100, req);
    ASSERT_FALSE(st.ok()) << n;
    EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  }
  const Status big = DecodeMatRequest(frame, 9, req);
  ASSERT_FALSE(big.ok());
  EXPECT_NE(big.message().find("at most 9"), std::string::npos) << big.message();
  const Status trail = DecodeMatRequest(frame + "x", 100, req);
  ASSERT_FALSE(trail.ok());
  EXPECT_NE(trail.message().find("after its end"), std::string::npos) << trail.message();
  std::string bad = frame;
  bad[0] = 'X';
  EXPECT_FALSE(DecodeMatRequest(bad, 100, req).ok());
  // A path length beyond 64 KiB is refused without reading it.
  std::string huge = "JLMATRQ2";
  huge += std::string("\xff\xff\xff\x7f", 4);
  EXPECT_NE(DecodeMatRequest(huge, 100, req).message().find("longer than 64 KiB"),
            std::string::npos);
}

TEST(MatImportFrame, ResultRoundTripsSignalsAndErrors) {
  MatSignals m;
  m.t = {0, 0.5, 1};
  m.u = {1, -2, 3.25};
  m.y = {1e300, -0.0, 7};
  m.dt = 0.5;
  m.description = "MAT 5 file; t = t (double 3x1)";
  m.kept = {{"vir", {4, 5, 6}}, {"rec.force", {-1, 0, 1}}};
  const std::string frame = EncodeMatResult(m);
  EXPECT_LE(frame.size(), MaxMatResultBytes(3, 2));
  auto r = DecodeMatResult(frame, 3);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->t, m.t);
  EXPECT_EQ(r->u, m.u);
  EXPECT_EQ(r->y, m.y);
  EXPECT_EQ(r->dt, 0.5);
  EXPECT_EQ(r->description, m.description);
  EXPECT_EQ(r->kept, m.kept);

  const std::string err =
      EncodeMatResult(Result<MatSignals>(Status::Invalid("u", "no variable \"qx\"")));
  auto e = DecodeMatResult(err, 3);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(e.status().field(), "u");
  EXPECT_EQ(e.status().message(), "no variable \"qx\"");
}

TEST(MatImportFrame, ResultRefusesTruncatedOversizedAndTrailingBytes) {
  MatSignals m;
  m.t = {0, 1};
  m.u = {2, 3};
  m.y = {4, 5};
  m.dt = 1;
  const std::string frame = EncodeMatResult(m);
  for (size_t n = 0; n < frame.size(); ++n) {
    auto r = DecodeMatResult(frame.substr(0, n), 10);
    ASSERT_FALSE(r.ok()) << n;
    EXPECT_EQ(r.status().code(), StatusCode::kInternal);
  }
  auto big = DecodeMatResult(frame, 1);  // two samples where one is allowed
  ASSERT_FALSE(big.ok());
  EXPECT_NE(big.status().message().find("at most 1"), std::string::npos);
  EXPECT_FALSE(DecodeMatResult(frame + "x", 10).ok());
  const std::string err = EncodeMatResult(Result<MatSignals>(Status::Invalid("", "bad")));
  EXPECT_FALSE(DecodeMatResult(err + "x", 10).ok());
  std::string code = err;
  code[9] = 99;  // an unknown status code
  EXPECT_FALSE(DecodeMatResult(code, 10).ok());
}

TEST(MatListFrame, RequestAndResultRoundTrip) {
  const std::string bytes("MATLAB 5.0\0\1\2\xff", 14);
  const std::string frame = EncodeMatListRequest(bytes, 4321);
  EXPECT_EQ(frame, EncodeMatListRequestHead(bytes.size(), 4321) + bytes);
  EXPECT_LE(frame.size(), MaxMatRequestBytes(bytes.size()));
  MatRequest req;
  ASSERT_TRUE(DecodeMatRequest(frame, 100, req).ok());
  EXPECT_TRUE(req.list);
  EXPECT_EQ(req.bytes, bytes);
  EXPECT_EQ(req.sel.max_bytes, 4321u);
  MatRequest small;
  EXPECT_FALSE(DecodeMatRequest(frame, 10, small).ok()) << "a file over the bound";
  for (size_t cut = 0; cut < frame.size(); ++cut) {
    MatRequest r;
    EXPECT_FALSE(DecodeMatRequest(frame.substr(0, cut), 100, r).ok()) << cut;
  }
  MatRequest trailing;
  EXPECT_FALSE(DecodeMatRequest(frame + "x", 100, trailing).ok());

  MatListing l;
  l.format = "MAT 5";
  l.total = 7;
  l.variables = {{"rec.act_pos_se_deg", "double", {6, 2501}, true},
                 {"rec", "struct", {1, 1}, false}};
  const std::string res = EncodeMatListResult(l);
  EXPECT_LE(res.size(), MaxMatListResultBytes());
  auto back = DecodeMatListResult(res);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->format, "MAT 5");
  EXPECT_EQ(back->total, 7u);
  ASSERT_EQ(back->variables.size(), 2u);
  EXPECT_EQ(back->variables[0].path, "rec.act_pos_se_deg");
  EXPECT_EQ(back->variables[0].klass, "double");
  EXPECT_EQ(back->variables[0].dims, (std::vector<uint64_t>{6, 2501}));
  EXPECT_TRUE(back->variables[0].numeric);
  EXPECT_FALSE(back->variables[1].numeric);
  for (size_t cut = 0; cut < res.size(); ++cut)
    EXPECT_EQ(DecodeMatListResult(res.substr(0, cut)).status().code(), StatusCode::kInternal)
        << cut;
  EXPECT_FALSE(DecodeMatListResult(res + "x").ok());
  const Status err = Status::Invalid("", "the body is not a MAT file");
  auto e = DecodeMatListResult(EncodeMatListResult(err));
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(e.status().message(), err.message());
  // An import's result frame is not a listing's, nor the other way round.
  EXPECT_FALSE(DecodeMatListResult(EncodeMatResult(err)).ok());
  EXPECT_EQ(DecodeMatResult(res, 10).status().code(), StatusCode::kInternal);
}

}  // namespace
}  // namespace jointlab::matfile
