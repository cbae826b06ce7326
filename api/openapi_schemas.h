// Inside the api room: the OpenAPI document's component schemas (openapi_schemas.cpp), for the
// document openapi.cpp assembles.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace jointlab::api {

/// {"$ref": "#/components/schemas/NAME"}.
nlohmann::json Ref(const std::string& name);
/// Every component schema, by name (Job, JobSpec, Error, Study, Dataset...).
nlohmann::json Schemas();

}  // namespace jointlab::api
