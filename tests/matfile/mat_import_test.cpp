// Reading t, u, y out of MAT files this test writes itself with libmatio (MAT 5 plain and
// compressed, MAT 7.3 when this libmatio has HDF5, MAT 4), every refusal, and the EMPS
// benchmark's own file against its CSV.
#include "jointlab/matfile/mat_import.h"

#include "support/temp_dir.h"

#include <stdlib.h>
#include <unistd.h>

#include <cmath>
#include <complex>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>
#include <matio.h>

namespace jointlab::matfile {
namespace {

namespace fs = std::filesystem;

struct VarFreer {
  void operator()(matvar_t* v) const { Mat_VarFree(v); }
};
using VarPtr = std::unique_ptr<matvar_t, VarFreer>;

using jltest::TempDir;

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A numeric variable of `rows` x `cols` (column-major `data`, which is copied).
template <typename T>
VarPtr Numeric(const char* name, matio_classes cls, matio_types type, size_t rows, size_t cols,
               std::vector<T> data, int flags = 0) {
  size_t dims[2] = {rows, cols};
  return VarPtr(Mat_VarCreate(name, cls, type, 2, dims, data.data(), flags));
}
VarPtr Doubles(const char* name, size_t rows, size_t cols, std::vector<double> data) {
  return Numeric(name, MAT_C_DOUBLE, MAT_T_DOUBLE, rows, cols, std::move(data));
}
VarPtr Column(const char* name, std::vector<double> data) {
  const size_t n = data.size();
  return Doubles(name, n, 1, std::move(data));
}
VarPtr Row(const char* name, std::vector<double> data) {
  const size_t n = data.size();
  return Doubles(name, 1, n, std::move(data));
}

// A 1x1 struct (or 1xN struct array) with the given fields; `fields[e * names + f]` is field f
// of element e. The struct takes the fields.
VarPtr Struct(const char* name, const std::vector<const char*>& names, std::vector<VarPtr> fields,
              size_t elements = 1) {
  std::vector<const char*> list = names;
  list.push_back(nullptr);
  size_t dims[2] = {1, elements};
  VarPtr s(Mat_VarCreateStruct2(name, 2, dims, list.data()));
  for (size_t i = 0; i < fields.size(); ++i)
    Mat_VarSetStructFieldByIndex(s.get(), i % names.size(), i / names.size(), fields[i].release());
  return s;
}

// A 1xN cell array of `elements` (taken).
VarPtr Cell(const char* name, std::vector<VarPtr> elements) {
  size_t dims[2] = {1, elements.size()};
  VarPtr c(Mat_VarCreate(name, MAT_C_CELL, MAT_T_CELL, 2, dims, nullptr, 0));
  for (size_t i = 0; i < elements.size(); ++i)
    Mat_VarSetCell(c.get(), static_cast<int>(i), elements[i].release());
  return c;
}

// Writes `vars` as a MAT file of version `ft` and returns its bytes; "" when this libmatio
// cannot write that version.
std::string WriteMat(std::vector<VarPtr> vars, mat_ft ft = MAT_FT_MAT5,
                     matio_compression comp = MAT_COMPRESSION_NONE) {
  TempDir dir;
  const std::string path = dir.path() + "/test.mat";
  mat_t* mat = Mat_CreateVer(path.c_str(), nullptr, ft);
  if (mat == nullptr) return "";
  for (VarPtr& v : vars) EXPECT_EQ(Mat_VarWrite(mat, v.get(), comp), 0) << v->name;
  Mat_Close(mat);
  return ReadFile(path);
}

bool Mat73Supported() {
  TempDir dir;
  const std::string path = dir.path() + "/probe.mat";
  mat_t* mat = Mat_CreateVer(path.c_str(), nullptr, MAT_FT_MAT73);
  if (mat == nullptr) return false;
  Mat_Close(mat);
  return true;
}

std::vector<double> Ramp(size_t n, double step, double start = 0) {
  std::vector<double> v(n);
  for (size_t k = 0; k < n; ++k) v[k] = start + static_cast<double>(k) * step;
  return v;
}

// Smooth, incompressible-ish samples: a sine of k.
std::vector<double> Wave(size_t n, double phase = 0) {
  std::vector<double> v(n);
  for (size_t k = 0; k < n; ++k) v[k] = std::sin(0.37 * static_cast<double>(k) + phase) * 1.234;
  return v;
}

MatSelection Select(std::string t, std::string u, std::string y, double dt = 0) {
  MatSelection s;
  s.t = std::move(t);
  s.u = std::move(u);
  s.y = std::move(y);
  s.dt = dt;
  return s;
}

// The standard small record: t (5x1, step 0.01), u (1x5 row), y (5x1).
std::vector<VarPtr> SmallRecord() {
  std::vector<VarPtr> v;
  v.push_back(Column("t", Ramp(5, 0.01)));
  v.push_back(Row("u", {1, 2, 3, 4, 5}));
  v.push_back(Column("y", {10, 20, 30, 40, 50}));
  return v;
}

// Expects a refusal on `field` whose message holds every one of `parts`.
void ExpectRefused(const Result<MatSignals>& r, const std::string& field,
                   const std::vector<std::string>& parts) {
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << r.status().ToString();
  EXPECT_EQ(r.status().field(), field) << r.status().ToString();
  for (const std::string& p : parts)
    EXPECT_NE(r.status().message().find(p), std::string::npos)
        << "missing \"" << p << "\" in: " << r.status().message();
}

// ---- what is read

void ExpectSmallRecord(const std::string& bytes, const std::string& version) {
  auto r = ReadMatSignals(bytes, Select("t", "u", "y"));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->t, Ramp(5, 0.01));
  EXPECT_EQ(r->u, (std::vector<double>{1, 2, 3, 4, 5}));
  EXPECT_EQ(r->y, (std::vector<double>{10, 20, 30, 40, 50}));
  EXPECT_NEAR(r->dt, 0.01, 1e-15);
  EXPECT_NE(r->description.find(version + " file"), std::string::npos) << r->description;
  EXPECT_NE(r->description.find("u = u (double 1x5)"), std::string::npos) << r->description;
  EXPECT_NE(r->description.find("y = y (double 5x1)"), std::string::npos) << r->description;
}

TEST(MatImportTest, PlainVectorsOfEitherOrientationMat5) {
  ExpectSmallRecord(WriteMat(SmallRecord()), "MAT 5");
}

TEST(MatImportTest, PlainVectorsMat5Compressed) {
  ExpectSmallRecord(WriteMat(SmallRecord(), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB), "MAT 5");
}

TEST(MatImportTest, PlainVectorsMat73) {
  if (!Mat73Supported()) GTEST_SKIP() << "this libmatio writes no MAT 7.3 (built without HDF5)";
  ExpectSmallRecord(WriteMat(SmallRecord(), MAT_FT_MAT73), "MAT 7.3");
}

TEST(MatImportTest, PlainVectorsMat4) {
  ExpectSmallRecord(WriteMat(SmallRecord(), MAT_FT_MAT4), "MAT 4");
}

// A record deep in structs: rec.meta.time, rec.act.pos_deg.
std::vector<VarPtr> NestedRecord() {
  std::vector<VarPtr> inner_f;
  inner_f.push_back(Column("", Ramp(4, 0.004)));
  std::vector<VarPtr> act_f;
  act_f.push_back(Column("", {0.1, 0.2, 0.3, 0.4}));
  act_f.push_back(Column("", {1.1, 1.2, 1.3, 1.4}));
  std::vector<VarPtr> rec_f;
  rec_f.push_back(Struct("", {"time"}, std::move(inner_f)));
  rec_f.push_back(Struct("", {"ref_pos_deg", "act_pos_se_deg"}, std::move(act_f)));
  std::vector<VarPtr> v;
  v.push_back(Struct("rec", {"meta", "act"}, std::move(rec_f)));
  return v;
}

TEST(MatImportTest, NestedStructPaths) {
  for (auto comp : {MAT_COMPRESSION_NONE, MAT_COMPRESSION_ZLIB}) {
    auto r =
        ReadMatSignals(WriteMat(NestedRecord(), MAT_FT_MAT5, comp),
                       Select("rec.meta.time", "rec.act.ref_pos_deg", "rec.act.act_pos_se_deg"));
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->t, Ramp(4, 0.004));
    EXPECT_EQ(r->u, (std::vector<double>{0.1, 0.2, 0.3, 0.4}));
    EXPECT_EQ(r->y, (std::vector<double>{1.1, 1.2, 1.3, 1.4}));
  }
  if (!Mat73Supported()) GTEST_SKIP() << "this libmatio writes no MAT 7.3 (built without HDF5)";
  auto r = ReadMatSignals(WriteMat(NestedRecord(), MAT_FT_MAT73),
                          Select("rec.meta.time", "rec.act.ref_pos_deg", "rec.act.act_pos_se_deg"));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->y, (std::vector<double>{1.1, 1.2, 1.3, 1.4}));
}

TEST(MatImportTest, CellElementsAndStructArrayElementsAreZeroBased) {
  std::vector<VarPtr> cells;
  cells.push_back(Column("", {9, 9, 9}));
  cells.push_back(Column("", {1, 2, 3}));
  std::vector<VarPtr> runs_f;  // runs(1).y, runs(2).y in MATLAB's words
  runs_f.push_back(Column("", {7, 7, 7}));
  runs_f.push_back(Column("", {4, 5, 6}));
  std::vector<VarPtr> v;
  v.push_back(Column("t", Ramp(3, 0.5)));
  v.push_back(Cell("c", std::move(cells)));
  v.push_back(Struct("runs", {"y"}, std::move(runs_f), 2));
  for (auto comp : {MAT_COMPRESSION_NONE, MAT_COMPRESSION_ZLIB}) {
    std::vector<VarPtr> copy;
    for (const VarPtr& x : v) copy.emplace_back(Mat_VarDuplicate(x.get(), 1));
    auto r = ReadMatSignals(WriteMat(std::move(copy), MAT_FT_MAT5, comp),
                            Select("t", "c{1}", "runs{1}.y"));
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->u, (std::vector<double>{1, 2, 3}));
    EXPECT_EQ(r->y, (std::vector<double>{4, 5, 6}));
  }
}

TEST(MatImportTest, MatrixRowAndColumnByZeroBasedIndex) {
  // m is 3 x 4 (column-major): m(r, c) = 10 * r + c.
  std::vector<double> m(12);
  for (size_t c = 0; c < 4; ++c)
    for (size_t r = 0; r < 3; ++r)
      m[r + 3 * c] = 10.0 * static_cast<double>(r) + static_cast<double>(c);
  std::vector<VarPtr> fields;
  fields.push_back(Doubles("", 3, 4, m));
  std::vector<VarPtr> v;
  v.push_back(Struct("rec", {"ref_pos_deg"}, std::move(fields)));
  v.push_back(Doubles("x", 4, 2, {0, 1, 2, 3, 100, 101, 102, 103}));  // x(:,1) = 0..3
  auto r = ReadMatSignals(WriteMat(std::move(v), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB),
                          Select("x[:,0]", "rec.ref_pos_deg[2,:]", "x[:,1]"));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->t, (std::vector<double>{0, 1, 2, 3}));
  EXPECT_EQ(r->u, (std::vector<double>{20, 21, 22, 23}));
  EXPECT_EQ(r->y, (std::vector<double>{100, 101, 102, 103}));
  EXPECT_DOUBLE_EQ(r->dt, 1.0);
  EXPECT_NE(r->description.find("u = rec.ref_pos_deg[2,:] (double 3x4)"), std::string::npos)
      << r->description;
}

TEST(MatImportTest, SingleAndIntegerClassesBecomeDouble) {
  std::vector<VarPtr> v;
  v.push_back(Numeric<float>("t", MAT_C_SINGLE, MAT_T_SINGLE, 4, 1, {0.0f, 0.25f, 0.5f, 0.75f}));
  v.push_back(Numeric<float>("u", MAT_C_SINGLE, MAT_T_SINGLE, 1, 4, {0.1f, -2.5f, 3.0f, 1e-3f}));
  v.push_back(Numeric<int32_t>("y", MAT_C_INT32, MAT_T_INT32, 4, 1, {-7, 0, 65536, 2147483647}));
  v.push_back(Numeric<uint16_t>("w", MAT_C_UINT16, MAT_T_UINT16, 4, 1, {1, 2, 3, 65535}));
  v.push_back(Numeric<int8_t>("s", MAT_C_INT8, MAT_T_INT8, 4, 1, {-128, 0, 1, 127}));
  const std::string bytes = WriteMat(std::move(v), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB);
  auto r = ReadMatSignals(bytes, Select("t", "u", "y"));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->t, (std::vector<double>{0, 0.25, 0.5, 0.75}));
  EXPECT_EQ(r->u, (std::vector<double>{static_cast<double>(0.1f), -2.5, 3.0,
                                       static_cast<double>(1e-3f)}));
  EXPECT_EQ(r->y, (std::vector<double>{-7, 0, 65536, 2147483647}));
  EXPECT_NE(r->description.find("single 4x1"), std::string::npos);
  EXPECT_NE(r->description.find("int32 4x1"), std::string::npos);
  auto w = ReadMatSignals(bytes, Select("t", "w", "s"));
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  EXPECT_EQ(w->u, (std::vector<double>{1, 2, 3, 65535}));
  EXPECT_EQ(w->y, (std::vector<double>{-128, 0, 1, 127}));
}

TEST(MatImportTest, DtWithoutTimeGivesKTimesDt) {
  std::vector<VarPtr> v;
  v.push_back(Column("qg", {1, 2, 3}));
  v.push_back(Column("qm", {4, 5, 6}));
  auto r = ReadMatSignals(WriteMat(std::move(v)), Select("", "qg", "qm", 0.004));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->t, (std::vector<double>{0, 0.004, 0.008}));
  EXPECT_EQ(r->dt, 0.004);
  EXPECT_NE(r->description.find("t = k * 0.004 s"), std::string::npos) << r->description;
}

TEST(MatImportTest, GivenDtIsTheStepTheTimeMustKeep) {
  auto ok = ReadMatSignals(WriteMat(SmallRecord()), Select("t", "u", "y", 0.01));
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(ok->dt, 0.01);
  ExpectRefused(ReadMatSignals(WriteMat(SmallRecord()), Select("t", "u", "y", 0.02)), "t",
                {"t (double 5x1)", "uniform spacing of 0.02 s", "sample 1"});
}

// ---- refusals: each names the signal, what it found, and the file's variables

const char* kListing = "the file holds: t (double 5x1), u (double 1x5), y (double 5x1)";

TEST(MatImportTest, MissingVariableListsTheFile) {
  ExpectRefused(ReadMatSignals(WriteMat(SmallRecord()), Select("t", "qx", "y")), "u",
                {"no variable \"qx\"", kListing});
  ExpectRefused(ReadMatSignals(WriteMat(SmallRecord(), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB),
                               Select("time", "u", "y")),
                "t", {"no variable \"time\"", kListing});
}

TEST(MatImportTest, MissingFieldListsTheStructsFields) {
  auto r = ReadMatSignals(WriteMat(NestedRecord()),
                          Select("rec.meta.time", "rec.act.pos", "rec.act.act_pos_se_deg"));
  ExpectRefused(r, "u",
                {"rec.act (struct 1x1) has no field \"pos\"",
                 "its fields: ref_pos_deg (double 4x1), act_pos_se_deg (double 4x1)",
                 "the file holds: rec (struct 1x1: meta, act)"});
  ExpectRefused(
      ReadMatSignals(WriteMat(NestedRecord()),
                     Select("rec.meta.time", "rec.act.ref_pos_deg.x", "rec.act.act_pos_se_deg")),
      "u", {"rec.act.ref_pos_deg (double 4x1) is not a struct", "\"x\""});
}

TEST(MatImportTest, ClassesThatAreNoRealVectorAreRefused) {
  std::vector<double> re = {1, 2, 3, 4, 5}, im = {0, 1, 0, 1, 0};
  mat_complex_split_t z{re.data(), im.data()};
  size_t d51[2] = {5, 1};
  std::vector<VarPtr> v = SmallRecord();
  v.emplace_back(Mat_VarCreate("z", MAT_C_DOUBLE, MAT_T_DOUBLE, 2, d51, &z, MAT_F_COMPLEX));
  // A 5x1 sparse column with two non-zeros.
  std::vector<mat_uint32_t> ir = {0, 3}, jc = {0, 2};
  std::vector<double> sd = {1.5, 2.5};
  mat_sparse_t sp{};
  sp.nzmax = 2;
  sp.ir = ir.data();
  sp.nir = 2;
  sp.jc = jc.data();
  sp.njc = 2;
  sp.ndata = 2;
  sp.data = sd.data();
  v.emplace_back(Mat_VarCreate("sp", MAT_C_SPARSE, MAT_T_DOUBLE, 2, d51, &sp, 0));
  char text[] = "hello";
  size_t d15[2] = {1, 5};
  v.emplace_back(Mat_VarCreate("name", MAT_C_CHAR, MAT_T_UINT8, 2, d15, text, 0));
  v.push_back(
      Numeric<uint8_t>("flags", MAT_C_UINT8, MAT_T_UINT8, 5, 1, {1, 0, 1, 1, 0}, MAT_F_LOGICAL));
  std::vector<VarPtr> cells;
  cells.push_back(Column("", {1, 2, 3, 4, 5}));
  v.push_back(Cell("c", std::move(cells)));
  std::vector<VarPtr> fields;
  fields.push_back(Column("", {1, 2, 3, 4, 5}));
  v.push_back(Struct("s", {"pos"}, std::move(fields)));
  for (auto comp : {MAT_COMPRESSION_NONE, MAT_COMPRESSION_ZLIB}) {
    std::vector<VarPtr> copy;
    for (const VarPtr& x : v) copy.emplace_back(Mat_VarDuplicate(x.get(), 1));
    const std::string bytes = WriteMat(std::move(copy), MAT_FT_MAT5, comp);
    const std::string listing =
        "the file holds: t (double 5x1), u (double 1x5), y (double 5x1), z (complex double 5x1), "
        "sp (sparse 5x1), name (char 1x5), flags (logical 5x1), c (cell 1x1), "
        "s (struct 1x1: pos)";
    ExpectRefused(ReadMatSignals(bytes, Select("t", "z", "y")), "u",
                  {"z (complex double 5x1) is complex", listing});
    ExpectRefused(ReadMatSignals(bytes, Select("t", "u", "sp")), "y",
                  {"sp (sparse 5x1) is sparse", listing});
    ExpectRefused(ReadMatSignals(bytes, Select("t", "name", "y")), "u",
                  {"name (char 1x5) is text", listing});
    ExpectRefused(ReadMatSignals(bytes, Select("t", "flags", "y")), "u",
                  {"flags (logical 5x1) is logical", listing});
    ExpectRefused(ReadMatSignals(bytes, Select("t", "c", "y")), "u",
                  {"c (cell 1x1) is a cell array", "c{i}", listing});
    ExpectRefused(ReadMatSignals(bytes, Select("t", "u", "s")), "y",
                  {"s (struct 1x1) is a struct", "its fields: pos (double 5x1)", listing});
    // The right element of each reads.
    auto ok = ReadMatSignals(bytes, Select("t", "c{0}", "s.pos"));
    ASSERT_TRUE(ok.ok()) << ok.status().ToString();
    EXPECT_EQ(ok->u, ok->y);
  }
}

TEST(MatImportTest, MatrixWithoutIndexIsRefused) {
  std::vector<VarPtr> v = SmallRecord();
  v.push_back(Doubles("m", 2, 5, Ramp(10, 1)));
  ExpectRefused(ReadMatSignals(WriteMat(std::move(v)), Select("t", "m", "y")), "u",
                {"m (double 2x5) is a matrix, not a vector", "m[r,:] (r < 2)", "m[:,c] (c < 5)",
                 "zero-based", "the file holds: t (double 5x1)", "m (double 2x5)"});
}

TEST(MatImportTest, IndicesOutOfRangeAreRefused) {
  std::vector<VarPtr> v = SmallRecord();
  v.push_back(Doubles("m", 2, 5, Ramp(10, 1)));
  std::vector<VarPtr> cells;
  cells.push_back(Column("", {1, 2, 3, 4, 5}));
  cells.push_back(Column("", {1, 2, 3, 4, 5}));
  v.push_back(Cell("c", std::move(cells)));
  std::vector<VarPtr> runs_f;
  runs_f.push_back(Column("", {1, 2, 3, 4, 5}));
  v.push_back(Struct("runs", {"y"}, std::move(runs_f)));
  const std::string bytes = WriteMat(std::move(v), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB);
  ExpectRefused(ReadMatSignals(bytes, Select("t", "m[2,:]", "y")), "u",
                {"row 2 is out of range", "m (double 2x5) has rows 0..1", "c (cell 1x2)"});
  ExpectRefused(ReadMatSignals(bytes, Select("t", "u", "m[:,5]")), "y",
                {"column 5 is out of range", "m (double 2x5) has columns 0..4"});
  ExpectRefused(ReadMatSignals(bytes, Select("t", "c{2}", "y")), "u",
                {"element 2 of c is out of range", "c (cell 1x2) has elements 0..1"});
  ExpectRefused(ReadMatSignals(bytes, Select("t", "runs{1}.y", "y")), "u",
                {"element 1 of runs is out of range", "runs (struct 1x1) has elements 0..0"});
  ExpectRefused(ReadMatSignals(bytes, Select("t", "u{0}", "y")), "u",
                {"u (double 1x5) is neither a cell array nor a struct array"});
}

TEST(MatImportTest, KeptSignalsComeBesideUAndYInTheirOrder) {
  // A log's other channels: a plain vector, a struct field and a matrix row, as stored.
  std::vector<double> m(10);
  for (size_t c = 0; c < 5; ++c)
    for (size_t r = 0; r < 2; ++r)
      m[r + 2 * c] = 100.0 * static_cast<double>(r) + static_cast<double>(c);
  std::vector<VarPtr> fields;
  fields.push_back(Column("", {7, 8, 9, 10, 11}));
  std::vector<VarPtr> v = SmallRecord();
  v.push_back(Row("vir", {0.5, 0.25, 0.125, 0.0625, 0.03125}));
  v.push_back(Struct("rec", {"force"}, std::move(fields)));
  v.push_back(Doubles("mx", 2, 5, m));
  MatSelection sel = Select("t", "u", "y");
  sel.keep = {"vir", "rec.force", "mx[1,:]"};
  auto r = ReadMatSignals(WriteMat(std::move(v), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB), sel);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->u, (std::vector<double>{1, 2, 3, 4, 5}));
  ASSERT_EQ(r->kept.size(), 3u);
  EXPECT_EQ(r->kept[0].first, "vir");
  EXPECT_EQ(r->kept[0].second, (std::vector<double>{0.5, 0.25, 0.125, 0.0625, 0.03125}));
  EXPECT_EQ(r->kept[1].first, "rec.force");
  EXPECT_EQ(r->kept[1].second, (std::vector<double>{7, 8, 9, 10, 11}));
  EXPECT_EQ(r->kept[2].first, "mx[1,:]");
  EXPECT_EQ(r->kept[2].second, (std::vector<double>{100, 101, 102, 103, 104}));
  EXPECT_NE(r->description.find("kept vir (double 1x5)"), std::string::npos) << r->description;
  // Without keep there is nothing kept.
  EXPECT_TRUE(ReadMatSignals(WriteMat(SmallRecord()), Select("t", "u", "y"))->kept.empty());
}

TEST(MatImportTest, KeptSignalsAreCheckedLikeTheOthersNamingKeep) {
  std::vector<VarPtr> v = SmallRecord();
  v.push_back(Column("short", {1, 2, 3}));
  v.push_back(Column("bad", {1, 2, std::nan(""), 4, 5}));
  const std::string bytes = WriteMat(std::move(v));
  MatSelection sel = Select("t", "u", "y");
  sel.keep = {"short"};
  ExpectRefused(ReadMatSignals(bytes, sel), "keep",
                {"short (double 3x1) has 3 samples, but u = u (double 1x5) has 5",
                 "a kept signal needs the length of u"});
  sel.keep = {"nothere"};
  ExpectRefused(ReadMatSignals(bytes, sel), "keep", {"no variable \"nothere\"", "the file holds"});
  sel.keep = {"bad"};
  ExpectRefused(ReadMatSignals(bytes, sel), "keep", {"2"});
  sel.keep = {"u[", "y"};
  EXPECT_EQ(sel.Validate().field(), "keep");
  sel.keep.assign(kMaxKept + 1, "y");
  EXPECT_EQ(sel.Validate().field(), "keep");
  EXPECT_NE(sel.Validate().message().find("at most 16"), std::string::npos);
}

TEST(MatImportTest, Mat4MatrixLargerThanTheFileIsRefusedBeforeLibmatioReadsIt) {
  // A valid MAT 4 file, then a matrix header that declares 100000 x 100000 doubles (80 GB) with
  // 16 bytes after it: libmatio would allocate and read it (a fuzzer's 160-byte file took 13 s
  // and 2 GB in process).
  std::string bytes = WriteMat(SmallRecord(), MAT_FT_MAT4);
  const int32_t head[5] = {0, 100000, 100000, 0, 2};
  bytes.append(reinterpret_cast<const char*>(head), sizeof head);
  bytes.append("z\0", 2);
  bytes.append(16, '\x11');
  // Refused by the header check (libmatio's own refusal would name an end of file).
  ExpectRefused(ReadMatSignals(bytes, Select("t", "u", "y")), "",
                {"the MAT 4 file is damaged or truncated",
                 "its matrix 3 (zero-based) reaches past its end", "100000 x 100000 values"});
  // The valid part alone still reads.
  EXPECT_TRUE(ReadMatSignals(WriteMat(SmallRecord(), MAT_FT_MAT4), Select("t", "u", "y")).ok());
}

TEST(MatImportTest, LengthsThatDifferAreRefused) {
  std::vector<VarPtr> v;
  v.push_back(Column("t", Ramp(5, 0.01)));
  v.push_back(Row("u", {1, 2, 3, 4, 5}));
  v.push_back(Column("y", {1, 2, 3, 4}));
  v.push_back(Column("t6", Ramp(6, 0.01)));
  const std::string bytes = WriteMat(std::move(v));
  ExpectRefused(ReadMatSignals(bytes, Select("t", "u", "y")), "y",
                {"y (double 4x1) has 4 samples, but u = u (double 1x5) has 5",
                 "the file holds: t (double 5x1), u (double 1x5), y (double 4x1)"});
  ExpectRefused(ReadMatSignals(bytes, Select("t6", "u", "t")), "t",
                {"t6 (double 6x1) has 6 samples, but u = u (double 1x5) has 5"});
}

TEST(MatImportTest, TimeThatDoesNotIncreaseOrIsNotUniformIsRefused) {
  std::vector<VarPtr> v;
  v.push_back(Column("down", {0.04, 0.03, 0.02, 0.01, 0.0}));
  v.push_back(Column("gap", {0, 0.01, 0.02, 0.05, 0.06}));
  v.push_back(Column("flat", {1, 1, 1, 1, 1}));
  v.push_back(Column("one", {0}));
  v.push_back(Column("u1", {1}));
  v.push_back(Row("u", {1, 2, 3, 4, 5}));
  v.push_back(Column("y", {1, 2, 3, 4, 5}));
  const std::string bytes = WriteMat(std::move(v));
  const std::string listing = "the file holds: down (double 5x1), gap (double 5x1)";
  ExpectRefused(ReadMatSignals(bytes, Select("down", "u", "y")), "t",
                {"down (double 5x1) does not increase", "t[0] = 0.04 s", listing});
  ExpectRefused(ReadMatSignals(bytes, Select("flat", "u", "y")), "t",
                {"flat (double 5x1) does not increase"});
  ExpectRefused(ReadMatSignals(bytes, Select("gap", "u", "y")), "t",
                {"gap (double 5x1) breaks the uniform spacing of 0.015 s", "at sample 1", listing});
  ExpectRefused(ReadMatSignals(bytes, Select("one", "u1", "u1")), "dt",
                {"one (double 1x1) has one sample", "dt=SECONDS"});
  auto given = ReadMatSignals(bytes, Select("one", "u1", "u1", 0.5));
  ASSERT_TRUE(given.ok()) << given.status().ToString();
  EXPECT_EQ(given->t.size(), 1u);
}

TEST(MatImportTest, JitteredLoggerTimeStampsAreUniform) {
  // Single-precision stamps of a 1 kHz log: off their grid by far less than 1% of dt.
  std::vector<float> t(2000);
  for (size_t k = 0; k < t.size(); ++k) t[k] = static_cast<float>(static_cast<double>(k) * 1e-3);
  std::vector<VarPtr> v;
  v.push_back(Numeric<float>("t", MAT_C_SINGLE, MAT_T_SINGLE, t.size(), 1, t));
  v.push_back(Column("u", Wave(2000)));
  v.push_back(Column("y", Wave(2000, 1)));
  auto r = ReadMatSignals(WriteMat(std::move(v)), Select("t", "u", "y"));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_NEAR(r->dt, 1e-3, 1e-9);
}

TEST(MatImportTest, NanAndInfSamplesAreRefusedWithTheirIndex) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<VarPtr> v = SmallRecord();
  v.push_back(Column("un", {1, 2, nan, 4, 5}));
  v.push_back(Column("ui", {1, 2, 3, 4, -inf}));
  v.push_back(Numeric<float>("tf", MAT_C_SINGLE, MAT_T_SINGLE, 5, 1,
                             {0, 0.01f, std::numeric_limits<float>::infinity(), 0.03f, 0.04f}));
  const std::string bytes = WriteMat(std::move(v), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB);
  ExpectRefused(ReadMatSignals(bytes, Select("t", "un", "y")), "u",
                {"un (double 5x1) has NaN at sample 2 (zero-based)", kListing});
  ExpectRefused(ReadMatSignals(bytes, Select("t", "u", "ui")), "y",
                {"ui (double 5x1) has -Inf at sample 4 (zero-based)"});
  ExpectRefused(ReadMatSignals(bytes, Select("tf", "u", "y")), "t",
                {"tf (single 5x1) has Inf at sample 2 (zero-based)"});
}

// A compressed record long enough that its elements are many bytes.
std::string LongCompressedRecord() {
  std::vector<VarPtr> v;
  v.push_back(Column("t", Ramp(4000, 1e-3)));
  v.push_back(Column("u", Wave(4000)));
  v.push_back(Column("y", Wave(4000, 0.5)));
  return WriteMat(std::move(v), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB);
}

TEST(MatImportTest, TruncatedFileIsRefused) {
  const std::string whole = LongCompressedRecord();
  ASSERT_TRUE(ReadMatSignals(whole, Select("t", "u", "y")).ok());
  for (size_t cut :
       {whole.size() - 1, whole.size() - 200, whole.size() / 2, whole.size() / 3, size_t{200}}) {
    auto r = ReadMatSignals(whole.substr(0, cut), Select("t", "u", "y"));
    ASSERT_FALSE(r.ok()) << "cut at " << cut;
    EXPECT_NE(r.status().message().find("damaged or truncated"), std::string::npos)
        << "cut at " << cut << ": " << r.status().ToString();
    EXPECT_NE(r.status().message().find("libmatio: "), std::string::npos) << r.status().message();
    EXPECT_EQ(r.status().message().find("/proc/"), std::string::npos) << r.status().message();
  }
  // Cut inside y, the last variable: the message names it (the field is the file's, "").
  ExpectRefused(ReadMatSignals(whole.substr(0, whole.size() - 200), Select("t", "u", "y")), "",
                {"libmatio stopped in or after the variable y (double 4000x1)",
                 "the file holds: t (double 4000x1), u (double 4000x1), y (double 4000x1)"});
  // Only t and u asked for: still refused, the file is not whole.
  ExpectRefused(ReadMatSignals(whole.substr(0, whole.size() - 200), Select("", "t", "u", 1e-3)), "",
                {"damaged or truncated"});
}

// The offset of the top-level element `index` of a MAT 5 file written here (little-endian tags:
// type, byte count; 128 bytes of header first).
size_t ElementOffset(const std::string& bytes, int index) {
  size_t pos = 128;
  for (int i = 0; i < index; ++i) {
    uint32_t n = 0;
    std::memcpy(&n, bytes.data() + pos + 4, 4);
    pos += 8 + n;
  }
  return pos;
}

TEST(MatImportTest, CompressedElementThatDoesNotInflateIsRefused) {
  const std::string whole = LongCompressedRecord();
  const size_t u_at = ElementOffset(whole, 1);
  // u's zlib header broken: libmatio cannot even read u's name and shape.
  std::string head = whole;
  head[u_at + 8] = static_cast<char>(head[u_at + 8] ^ 0x5a);
  ExpectRefused(ReadMatSignals(head, Select("t", "u", "y")), "",
                {"damaged or truncated", "in or after the variable t (double 4000x1)",
                 "libmatio: ", "the file holds: t (double 4000x1)"});
  // Deflate data broken inside u's samples.
  std::string body = whole;
  for (size_t i = u_at + 2000; i < u_at + 2064; ++i) body[i] = static_cast<char>(body[i] ^ 0x5a);
  ExpectRefused(ReadMatSignals(body, Select("t", "u", "y")), "u",
                {"the compressed data of its variable u are not one whole zlib stream (zlib: ",
                 "the file holds: t (double 4000x1), u (double 4000x1)"});
}

// libmatio alone reads `bytes` without a complaint; true when its u differs from `want`.
bool LibmatioReadsOtherU(const std::string& bytes, const std::vector<double>& want) {
  TempDir dir;
  const std::string path = dir.path() + "/damaged.mat";
  std::ofstream(path, std::ios::binary) << bytes;
  mat_t* mat = Mat_Open(path.c_str(), MAT_ACC_RDONLY);
  if (mat == nullptr) return false;
  VarPtr u(Mat_VarRead(mat, "u"));
  Mat_Close(mat);
  if (!u || u->data == nullptr || u->class_type != MAT_C_DOUBLE || u->nbytes != want.size() * 8)
    return false;
  return std::memcmp(u->data, want.data(), u->nbytes) != 0;
}

TEST(MatImportTest, CompressedDataThatStillDecodesIsRefusedByItsChecksum) {
  const std::string whole = LongCompressedRecord();
  const std::vector<double> u = Wave(4000);
  const size_t u_at = ElementOffset(whole, 1), y_at = ElementOffset(whole, 2);
  // One changed byte of u's deflate data that libmatio decodes into other numbers, unaware.
  size_t found = 0;
  for (size_t i = y_at - 400; i < y_at - 8 && !found; ++i) {
    std::string bytes = whole;
    bytes[i] = static_cast<char>(bytes[i] ^ 0x10);
    if (!LibmatioReadsOtherU(bytes, u)) continue;
    found = i;
    ExpectRefused(ReadMatSignals(bytes, Select("t", "u", "y")), "u",
                  {"the compressed data of its variable u are not one whole zlib stream",
                   "the file holds: t (double 4000x1), u (double 4000x1)"});
  }
  ASSERT_NE(found, 0u) << "no byte of u's data (at " << u_at << ") that libmatio misreads";
  // The same damage in an element nobody asked for still refuses the file.
  std::string bytes = whole;
  bytes[found] = static_cast<char>(bytes[found] ^ 0x10);
  ExpectRefused(ReadMatSignals(bytes, Select("t", "y", "y")), "", {"its variable u are not"});
}

TEST(MatImportTest, BodyThatIsNoMatFileIsRefused) {
  for (const std::string& body : {std::string("t,u,y\n0,1,2\n0.001,1,2\n"), std::string(300, '\0'),
                                  std::string("MATLAB 5.0 MAT-file, truncated header")}) {
    auto r = ReadMatSignals(body, Select("t", "u", "y"));
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("not a MAT file"), std::string::npos)
        << r.status().ToString();
    EXPECT_EQ(r.status().message().find("/proc/"), std::string::npos) << r.status().message();
  }
  ExpectRefused(ReadMatSignals("", Select("t", "u", "y")), "", {"the body is empty"});
}

TEST(MatImportTest, BoundsAreRefusedBeforeTheWork) {
  const std::string bytes = WriteMat(SmallRecord());
  MatSelection s = Select("t", "u", "y");
  s.max_bytes = bytes.size() - 1;
  ExpectRefused(ReadMatSignals(bytes, s), "", {"at most " + std::to_string(bytes.size() - 1)});
  s = Select("t", "u", "y");
  s.max_samples = 4;
  ExpectRefused(ReadMatSignals(bytes, s), "t",
                {"t (double 5x1) has 5 samples; at most 4 are read per signal", kListing});
  s = Select("t", "u", "y");
  s.max_variable_bytes = 300;  // t's 40 bytes fit, a struct of three would not
  ASSERT_TRUE(ReadMatSignals(bytes, s).ok());
  std::vector<VarPtr> v = SmallRecord();
  v.push_back(Column("big", Ramp(100, 1)));
  s.u = "big";
  s.y = "big";
  s.t = "";
  s.dt = 1;
  ExpectRefused(ReadMatSignals(WriteMat(std::move(v)), s), "u",
                {"variable big (double 100x1) needs", "at most 300 are read"});
}

TEST(MatImportTest, SelectionIsValidatedNamingTheField) {
  MatSelection s = Select("", "u", "y");
  ExpectRefused(ReadMatSignals("x", s), "t", {"is required", "dt=SECONDS"});
  EXPECT_EQ(s.Validate().field(), "t");
  EXPECT_EQ(Select("t", "", "y").Validate().field(), "u");
  EXPECT_EQ(Select("t", "u", "").Validate().field(), "y");
  EXPECT_EQ(Select("t", "u", "y", -1).Validate().field(), "dt");
  EXPECT_EQ(Select("t", "u", "y", std::nan("")).Validate().field(), "dt");
  const Status bad = Select("t", "rec..x", "y").Validate();
  EXPECT_EQ(bad.field(), "u");
  EXPECT_NE(bad.message().find("at character 5"), std::string::npos) << bad.message();
  EXPECT_TRUE(Select("", "u", "y", 0.004).Validate().ok());
  MatSelection z = Select("t", "u", "y");
  z.max_samples = 0;
  EXPECT_EQ(z.Validate().field(), "max_samples");
}

TEST(MatImportTest, NoFileIsLeftBehindAndImportsMayRunConcurrently) {
  TempDir tmp;
  const char* old = std::getenv("TMPDIR");
  const std::string saved = old != nullptr ? old : "";
  ::setenv("TMPDIR", tmp.path().c_str(), 1);
  const std::string mat5 = WriteMat(SmallRecord(), MAT_FT_MAT5, MAT_COMPRESSION_ZLIB);
  const std::string mat73 = Mat73Supported() ? WriteMat(SmallRecord(), MAT_FT_MAT73) : mat5;
  std::vector<std::thread> threads;
  std::vector<int> good(4, 0);
  for (int i = 0; i < 4; ++i)
    threads.emplace_back([&, i] {
      for (int k = 0; k < 10; ++k)
        good[static_cast<size_t>(i)] +=
            ReadMatSignals(i % 2 ? mat73 : mat5, Select("t", "u", "y")).ok() ? 1 : 0;
    });
  for (std::thread& t : threads) t.join();
  (void)ReadMatSignals(mat73.substr(0, mat73.size() / 2), Select("t", "u", "y"));
  if (old != nullptr)
    ::setenv("TMPDIR", saved.c_str(), 1);
  else
    ::unsetenv("TMPDIR");
  for (int g : good) EXPECT_EQ(g, 10);
  EXPECT_TRUE(fs::is_empty(tmp.path())) << "a temporary file was left in " << tmp.path();
}

// ---- the EMPS benchmark's own file against its CSV

struct CsvColumn {
  std::vector<double> values;
  std::vector<double> half_ulp;  // half a unit of the last printed digit
};

// Half a unit in the last place of a printed number ("0.00012172102" -> 5e-12, "7.45e-06" ->
// 5e-9).
double HalfUlp(const std::string& s) {
  const size_t e = s.find_first_of("eE");
  const std::string mant = s.substr(0, e);
  const int exp = e == std::string::npos ? 0 : std::stoi(s.substr(e + 1));
  const size_t dot = mant.find('.');
  const int decimals = dot == std::string::npos ? 0 : static_cast<int>(mant.size() - dot - 1);
  return 0.5 * std::pow(10.0, exp - decimals);
}

std::vector<CsvColumn> ReadCsv(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "t,u,y");
  std::vector<CsvColumn> cols(3);
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string cell;
    for (CsvColumn& c : cols) {
      std::getline(ss, cell, ',');
      c.values.push_back(std::stod(cell));
      c.half_ulp.push_back(HalfUlp(cell));
    }
  }
  return cols;
}

TEST(MatImportTest, EmpsFileEqualsItsCsv) {
  const std::string dir = std::string(JOINTLAB_SOURCE_DIR) + "/tests/data/emps/";
  const std::string bytes = ReadFile(dir + "DATA_EMPS.mat");
  ASSERT_FALSE(bytes.empty()) << "tests/data/emps/DATA_EMPS.mat is missing";
  auto r = ReadMatSignals(bytes, Select("t", "qg", "qm"));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->description,
            "MAT 5 file; t = t (double 24841x1), u = qg (double 24841x1), y = qm (double "
            "24841x1)");
  const std::vector<CsvColumn> csv = ReadCsv(dir + "train.csv");
  const std::vector<double>* mat[3] = {&r->t, &r->u, &r->y};
  for (size_t c = 0; c < 3; ++c) {
    ASSERT_EQ(mat[c]->size(), 24841u);
    ASSERT_EQ(csv[c].values.size(), 24841u);
    size_t off = 0;
    for (size_t k = 0; k < 24841; ++k) {
      const double tol = csv[c].half_ulp[k] * (1 + 1e-6) + 1e-300;
      if (std::fabs((*mat[c])[k] - csv[c].values[k]) > tol && off++ < 5)
        ADD_FAILURE() << "column "
                      << "tuy"[c] << " sample " << k << ": MAT " << (*mat[c])[k] << ", CSV "
                      << csv[c].values[k];
    }
    EXPECT_EQ(off, 0u) << "column "
                       << "tuy"[c];
  }
  EXPECT_NEAR(r->dt, 1e-3, 1e-8);
  // Its other variables are listed when a name is wrong.
  ExpectRefused(ReadMatSignals(bytes, Select("t", "qx", "qm")), "u",
                {"no variable \"qx\"",
                 "the file holds: gtau (double 1x1), kp (double 1x1), kv (double 1x1), qg (double "
                 "24841x1), qm (double 24841x1), t (double 24841x1), vir (double 24841x1)"});
}

// ---- the listing a user picks t, u and y from

// Every top-level variable and the fields of 1x1 structs, with class, shape and whether a
// signal can be read from it, in the file's order; each path listed reads back as a signal.
TEST(MatListTest, ListsVariablesFieldsClassesAndShapes) {
  std::vector<VarPtr> v = NestedRecord();
  v.push_back(Doubles("axes", 2, 3, {1, 2, 3, 4, 5, 6}));
  v.push_back(Cell("runs", [] {
    std::vector<VarPtr> e;
    e.push_back(Column("", {1, 2}));
    return e;
  }()));
  size_t cdims[2] = {1, 3};
  v.emplace_back(
      Mat_VarCreate("label", MAT_C_CHAR, MAT_T_UINT8, 2, cdims, const_cast<char*>("abc"), 0));
  v.push_back(Column("not a name", {1, 2, 3}));  // no path can give it: left out
  const std::vector<std::tuple<std::string, std::string, std::vector<uint64_t>, bool>> want = {
      {"rec", "struct", {1, 1}, false},
      {"rec.meta", "struct", {1, 1}, false},
      {"rec.meta.time", "double", {4, 1}, true},
      {"rec.act", "struct", {1, 1}, false},
      {"rec.act.ref_pos_deg", "double", {4, 1}, true},
      {"rec.act.act_pos_se_deg", "double", {4, 1}, true},
      {"axes", "double", {2, 3}, true},
      {"runs", "cell", {1, 1}, false},
      {"label", "char", {1, 3}, false}};
  for (auto comp : {MAT_COMPRESSION_NONE, MAT_COMPRESSION_ZLIB}) {
    std::vector<VarPtr> copy;
    for (VarPtr& x : v) copy.emplace_back(Mat_VarDuplicate(x.get(), 1));
    const std::string bytes = WriteMat(std::move(copy), MAT_FT_MAT5, comp);
    auto l = ListMatVariables(bytes, bytes.size());
    ASSERT_TRUE(l.ok()) << l.status().ToString();
    EXPECT_EQ(l->format, "MAT 5");
    EXPECT_EQ(l->total, want.size());
    ASSERT_EQ(l->variables.size(), want.size());
    for (size_t i = 0; i < want.size(); ++i) {
      const MatVariable& e = l->variables[i];
      EXPECT_EQ(e.path, std::get<0>(want[i])) << i;
      EXPECT_EQ(e.klass, std::get<1>(want[i])) << e.path;
      EXPECT_EQ(e.dims, std::get<2>(want[i])) << e.path;
      EXPECT_EQ(e.numeric, std::get<3>(want[i])) << e.path;
    }
    // What the listing offers is what the import reads.
    auto r = ReadMatSignals(
        bytes, Select(l->variables[2].path, l->variables[4].path, l->variables[6].path + "[1,:]"));
    EXPECT_FALSE(r.ok());  // axes' row has 3 samples, the others 4: the lengths must agree
    auto ok = ReadMatSignals(
        bytes, Select(l->variables[2].path, l->variables[4].path, l->variables[5].path));
    EXPECT_TRUE(ok.ok()) << ok.status().ToString();
  }
}

TEST(MatListTest, MatFourAndSevenThreeAreListedToo) {
  auto four = WriteMat(SmallRecord(), MAT_FT_MAT4);
  auto l4 = ListMatVariables(four, four.size());
  ASSERT_TRUE(l4.ok()) << l4.status().ToString();
  EXPECT_EQ(l4->format, "MAT 4");
  ASSERT_EQ(l4->variables.size(), 3u);
  EXPECT_EQ(l4->variables[1].path, "u");
  EXPECT_EQ(l4->variables[1].dims, (std::vector<uint64_t>{1, 5}));
  if (!Mat73Supported()) GTEST_SKIP() << "this libmatio writes no MAT 7.3 (built without HDF5)";
  auto h5 = WriteMat(NestedRecord(), MAT_FT_MAT73);
  auto l73 = ListMatVariables(h5, h5.size());
  ASSERT_TRUE(l73.ok()) << l73.status().ToString();
  EXPECT_EQ(l73->format, "MAT 7.3");
  std::vector<std::string> paths;
  for (const MatVariable& e : l73->variables) paths.push_back(e.path);
  EXPECT_NE(std::find(paths.begin(), paths.end(), "rec.act.act_pos_se_deg"), paths.end());
}

// The file as a whole is refused as the import refuses it (field ""), and a listing longer
// than kMaxListedVariables is cut there with the total said.
TEST(MatListTest, RefusesWhatIsNoMatFileAndCutsALongListing) {
  for (const std::string& body : {std::string(), std::string("t,u,y\n0,1,2\n")}) {
    auto l = ListMatVariables(body, 1 << 20);
    ASSERT_FALSE(l.ok());
    EXPECT_EQ(l.status().code(), StatusCode::kInvalidArgument);
    EXPECT_EQ(l.status().field(), "");
  }
  const std::string small = WriteMat(SmallRecord());
  auto big = ListMatVariables(small, small.size() - 1);
  ASSERT_FALSE(big.ok());
  EXPECT_NE(big.status().message().find("at most"), std::string::npos);
  auto cut = ListMatVariables(small.substr(0, small.size() - 7), small.size());
  EXPECT_FALSE(cut.ok()) << "a truncated file listed whole";
  std::vector<VarPtr> many;
  std::vector<std::string> names;
  for (size_t i = 0; i < kMaxListedVariables + 5; ++i) names.push_back("v" + std::to_string(i));
  for (const std::string& n : names) many.push_back(Column(n.c_str(), {1.0}));
  const std::string bytes = WriteMat(std::move(many));
  auto l = ListMatVariables(bytes, bytes.size());
  ASSERT_TRUE(l.ok()) << l.status().ToString();
  EXPECT_EQ(l->variables.size(), kMaxListedVariables);
  EXPECT_EQ(l->total, kMaxListedVariables + 5);
}

}  // namespace
}  // namespace jointlab::matfile
