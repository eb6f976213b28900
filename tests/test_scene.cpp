#include "kdem/scene.hpp"

#include <gtest/gtest.h>

TEST(Scene, Placeholder) { SUCCEED(); }
