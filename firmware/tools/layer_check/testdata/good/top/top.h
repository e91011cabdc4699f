#pragma once

int top();
